"""What ``import ddpkit`` leaves for later: numba until a kernel runs, the display, plotting,
dataset and cluster libraries until they are used (tests/test_warmup.py has the notice)."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import numpy as np
from numba.core.dispatcher import Dispatcher

from ddpkit import _jit

#: Loaded only by the features that need them.
LATER = ("numba", "llvmlite", "scipy", "matplotlib", "meshcat", "h5py", "dask",
         "distributed", "tqdm", "multiprocessing", "concurrent.futures")


def _loaded_after(code: str) -> list[str]:
    """The modules of LATER loaded in a fresh interpreter after running ``code``."""
    probe = (f"import sys, json\n{code}\n"
             f"print(json.dumps([m for m in {LATER!r} if m in sys.modules]))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          check=True)
    return json.loads(done.stdout.splitlines()[-1])


def test_import_and_build_load_no_numba_nor_display():
    assert _loaded_after("import ddpkit\nddpkit.problems.panda_reaching()") == []


def test_a_solve_loads_numba():
    code = ("import ddpkit\nddpkit.ILQR(ddpkit.problems.cartpole_swingup(N=5))"
            ".solve(maxiter=2, verbose=False)")
    assert "numba" in _loaded_after(code)


def test_kernels_become_dispatchers_at_first_call(tmp_path, monkeypatch):
    """A kernel declared with ddpkit's njit is a numba dispatcher once any kernel has run:
    the first call compiles it as numba's own decorator would, a kernel that calls another
    compiles, and so does a user's numba function that holds one under its own name."""
    (tmp_path / "lazy_kernels.py").write_text(
        "import numba\n"
        "from ddpkit._jit import njit\n\n\n"
        "@njit(cache=False)\ndef square(x):\n    return x * x\n\n\n"
        "@njit(cache=False)\ndef sum_of_squares(x):\n"
        "    s = 0.0\n    for v in x:\n        s += square(v)\n    return s\n\n\n"
        "@numba.njit\ndef user(x):\n    return sum_of_squares(x) + 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("lazy_kernels")
    assert isinstance(module.square, _jit.Kernel) and module.square.dispatcher is None
    assert module.square.py_func(3.0) == 9.0 and module.square.__name__ == "square"
    assert module.user(np.array([1.0, 2.0])) == 6.0  # numba types the Kernel: it binds
    assert isinstance(module.square.dispatcher, Dispatcher)
    assert module.sum_of_squares(np.array([1.0, 3.0])) == 10.0
    assert module.square.signatures  # a dispatcher's attribute, read through


def test_ddpkit_modules_hold_the_dispatchers_once_bound():
    from ddpkit import _dense

    _dense.cholesky(np.eye(2), 2, np.empty((2, 2)))
    assert isinstance(_dense.cholesky, Dispatcher)
    assert not _jit._PENDING


def test_solve_many_still_takes_an_executor():
    """batch imports concurrent.futures only when processes are used: an Executor a user
    made is still recognised."""
    from concurrent.futures import ThreadPoolExecutor

    import ddpkit as dk

    with ThreadPoolExecutor(1) as pool:
        (result,) = dk.solve_many([dk.problems.cartpole_swingup(N=5)], executor=pool,
                                  maxiter=2)
    assert result.iterations == 2


def test_first_calls_from_threads_all_see_a_dispatcher(tmp_path, monkeypatch):
    """Threads that make the first calls together each get a result: none sees a kernel
    half bound (numba made slow to make its dispatchers, so that they overlap)."""
    import time
    from concurrent.futures import ThreadPoolExecutor

    import numba

    numba_njit = numba.njit

    def slow_njit(*args, **options):
        time.sleep(0.02)
        return numba_njit(*args, **options)

    monkeypatch.setattr(numba, "njit", slow_njit)

    (tmp_path / "threaded_kernels.py").write_text(
        "from ddpkit._jit import njit\n\n\n" + "".join(
            f"@njit(cache=False)\ndef k{i}(x):\n    return x + {i}\n\n\n" for i in range(8)))
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("threaded_kernels")
    with ThreadPoolExecutor(8) as pool:
        results = list(pool.map(lambda i: getattr(module, f"k{i}")(1.0), range(8)))
    assert results == [1.0 + i for i in range(8)]
