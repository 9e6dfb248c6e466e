"""Compile ddpkit's numba kernels at a known time, and tell whether they still need it.

Every kernel is ``@njit(cache=True)``: the first process that calls it compiles it (some
seconds for the whole library) and writes the machine code to numba's on-disk cache
(``__pycache__/*.nbi``/``*.nbc`` beside the source, or ``NUMBA_CACHE_DIR``); later
processes load it in milliseconds. Without a word, a user's first ``ddpkit demo`` looks
hung and its first solve time is mostly compilation. This module lets the command line

- say so beforehand, once, when the cache is cold (:func:`cold_kernels`, :func:`notice`);
- compile everything up front (:func:`warm_up`, the ``ddpkit warmup`` command, for CI and
  installs);
- time a solve without its compilation (:func:`warm_up_solver`: the same solver on a tiny
  version of the same problem first, so that the timed solve only runs compiled code).
"""

from __future__ import annotations

import importlib
import sys
import time
from pathlib import Path
from typing import Callable, TextIO

#: The modules that define ``@njit(cache=True)`` kernels (tests/test_warmup.py checks the
#: list against the sources).
KERNEL_MODULES = ("ddpkit._dense", "ddpkit.policy", "ddpkit.solvers.kernels",
                  "ddpkit.analytic.cartpole", "ddpkit.costs.cost_sum",
                  "ddpkit.multibody.actuation", "ddpkit.multibody.free_fwd",
                  "ddpkit.multibody.contact_fwd", "ddpkit.multibody.impulse",
                  "ddpkit.multibody.integrators", "ddpkit.solvers.kkt",
                  "ddpkit.solvers.qp", "ddpkit.se3", "ddpkit.multibody.freeflyer",
                  "ddpkit.costs.frames", "ddpkit.costs.activation",
                  "ddpkit.costs.curvature", "ddpkit.multibody.second_order")

#: Seconds a cold :func:`warm_up` took per kernel it compiled, measured on a 2-core
#: machine (61 s for the whole library's 91); the notice scales it by the cold kernels.
SECONDS_PER_KERNEL = 0.67

#: The tiny reference problems :func:`warm_up` solves: a builder's name and its keywords.
TINY_PROBLEMS = (("cartpole_swingup", {"N": 5}), ("panda_reaching", {"N": 3}),
                 ("quadrotor", {"N": 3}),
                 ("quadruped_gait", {"gait": "trotting", "step_knots": 2,
                                     "support_knots": 1}),
                 ("biped_gait", {"step_knots": 2, "support_knots": 1}))  # 6D contacts
#: The tiny problems exact DDP also solves: their second-order terms have kernels.
EXACT_DDP = ("panda_reaching", "quadrotor")
#: The keyword of each builder that gives the bounded variant the box solvers solve (the
#: gaits have no bounds: FDDP alone).
BOUNDED = {"cartpole_swingup": {"u_bound": 10.0}, "panda_reaching": {"bounded": True},
           "quadrotor": {"bounded": True}}


def kernels() -> dict[str, object]:
    """The compiled-on-first-call kernels of ddpkit by qualified name ("module.function"):
    the cached numba dispatchers of :data:`KERNEL_MODULES`, except those inlined into
    their callers (``inline="always"``), which numba never compiles on their own."""
    from numba.core.dispatcher import Dispatcher

    from ddpkit import _jit

    for name in KERNEL_MODULES:
        importlib.import_module(name)
    _jit.bind()  # the kernels become numba dispatchers (not yet compiled)
    found = {}
    for name in KERNEL_MODULES:
        module = sys.modules[name]
        for attr, value in vars(module).items():
            if (isinstance(value, Dispatcher) and value.__module__ == name
                    and value.targetoptions.get("inline", "never") == "never"
                    and getattr(value, "_cache", None) is not None
                    and type(value._cache).__name__ != "NullCache"):
                found[f"{name}.{attr}"] = value
    return found


def _cached(dispatcher) -> bool:
    """Whether numba's cache holds machine code of ``dispatcher`` for its current source.

    Numba's index (``*.nbi``) is stamped with the source file's modification time and size:
    an index written for an older source loads as empty, so an edited module counts as
    cold, exactly as numba will treat it. Falls back to looking for the index file if
    numba's internals differ from 0.5x-0.6x's."""
    cache = dispatcher._cache
    try:
        return bool(cache._cache_file._load_index())
    except AttributeError:
        pattern = f"*.{dispatcher.py_func.__name__}-*.nbi"
        return any(Path(cache._cache_path).glob(pattern))


def cold_kernels() -> list[str]:
    """The names of the kernels that the next call will compile (not found in numba's
    on-disk cache for their current source); empty once :func:`warm_up` has run."""
    return [name for name, dispatcher in kernels().items() if not _cached(dispatcher)]


def notice(stream: TextIO | None = None, on_compile: bool = False) -> bool:
    """Say on ``stream`` (default stderr), in one line, that kernels are being compiled, so
    that a first run's silent seconds are explained; returns whether any kernel of the
    library is cold.

    By default the line is printed now, when any kernel is cold: the announcement of
    :func:`warm_up`, which compiles them all. With ``on_compile`` (a command that runs only
    some of them) it is printed when, and only if, numba starts compiling one of them in
    this process, before the first such compilation; a run that finds what it needs in
    the cache prints nothing."""
    cold = cold_kernels()
    if not cold:
        return False
    total = len(kernels())
    if on_compile:
        line = (f"ddpkit: compiling the kernels this run needs that are not in numba's "
                f"cache ({len(cold)} of the library's {total} are not), once; later runs "
                "load them ('ddpkit warmup' compiles them all up front)")
        _print_on_first_compile(line, stream, kernels().values())
        return True
    seconds = max(1, round(SECONDS_PER_KERNEL * len(cold)))
    print(f"ddpkit: compiling ddpkit's kernels ({len(cold)} not in numba's cache), once, "
          f"about {seconds} s; later runs load them ('ddpkit warmup' does it up front)",
          file=sys.stderr if stream is None else stream, flush=True)
    return True


#: The listener of numba's compilations that prints the ``on_compile`` notice.
_LISTENER = None


def _print_on_first_compile(line: str, stream: TextIO | None, dispatchers) -> None:
    """Print ``line`` before numba's next compilation of one of ``dispatchers`` (numba
    sends its "numba:compile" event on a cache miss only), once."""
    global _LISTENER
    from numba.core import event

    class FirstCompile(event.Listener):
        def on_start(self, ev):
            if self.line and id(ev.data["dispatcher"]) in self.watched:
                print(self.line, file=sys.stderr if self.stream is None else self.stream,
                      flush=True)
                self.line = None

        def on_end(self, ev):
            pass

    if _LISTENER is None:
        _LISTENER = FirstCompile()
        event.register("numba:compile", _LISTENER)
    _LISTENER.line, _LISTENER.stream = line, stream
    _LISTENER.watched = frozenset(id(d) for d in dispatchers)


def warm_up_solver(solver_class: type, builder: Callable, **keywords) -> float:
    """Seconds taken by a 2-iteration solve of ``solver_class`` on ``builder(**keywords)``
    (meant to be a tiny problem; its building is not timed): it compiles, or loads from
    the cache, every kernel that the same solver runs on the full-size problem (numba
    specialises on types and array ranks, not sizes), so that the full solve that follows
    times compiled code only."""
    solver = solver_class(builder(**keywords))
    start = time.perf_counter()
    solver.solve(maxiter=2, verbose=False)
    return time.perf_counter() - start


def warm_up(stream: TextIO | None = None) -> float:
    """Compile (or load) every kernel the library uses and return the seconds it took:
    the solver kernels (:func:`ddpkit.solvers.kernels.warm_up`), then FDDP and BoxFDDP
    (FDDP alone on a gait) for 2 iterations on each tiny problem of
    :data:`TINY_PROBLEMS`, which compiles the models' kernels, DDP on those of
    :data:`EXACT_DDP` (its second-order terms' kernels), and the one kernel they
    leave out (the inverse mass matrix of models with armature). Prints one line per step on ``stream`` if given."""
    import numpy as np

    from ddpkit import problems
    from ddpkit._dense import inverse_from_factor
    from ddpkit.solvers import DDP, BoxFDDP, FDDP, kernels as solver_kernels, kkt, qp

    start = time.perf_counter()
    step = time.perf_counter()
    solver_kernels.warm_up()
    kkt.warm_up()
    qp.warm_up()
    inverse_from_factor(np.eye(2), np.empty((2, 2)))
    if stream is not None:
        print(f"  solver kernels: {time.perf_counter() - step:.1f} s", file=stream)
    for name, keywords in TINY_PROBLEMS:
        builder = getattr(problems, name)
        solver_classes = (FDDP, BoxFDDP) if name in BOUNDED else (FDDP,)
        for solver_class in solver_classes + ((DDP,) if name in EXACT_DDP else ()):
            bounds = BOUNDED[name] if solver_class is BoxFDDP else {}
            seconds = warm_up_solver(solver_class, builder, **keywords, **bounds)
            if stream is not None:
                print(f"  {name}, {solver_class.__name__}: {seconds:.1f} s", file=stream)
    return time.perf_counter() - start
