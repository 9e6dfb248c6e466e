"""``njit`` with numba imported when a kernel first runs, not when ddpkit is imported.

Importing numba costs about a quarter of a second, more than the rest of ``import ddpkit``;
building a problem or drawing a result needs none of it. ``@njit(**options)`` here keeps
the function and its options in a :class:`Kernel`; the first call of any kernel (or
:func:`bind`) imports numba, makes every kernel declared so far the dispatcher
``numba.njit(**options)(function)`` would have made at import, and puts those
dispatchers in place of the kernels in ddpkit's modules. From then on every name is the
numba dispatcher itself: a kernel that calls another finds a dispatcher when numba types
it, Python callers pay nothing extra, and numba's on-disk cache (keyed by the function's
file, name and line) is the same as with numba's own decorator.
"""

from __future__ import annotations

import functools
import sys
import threading
from typing import Any, Callable

#: The kernels declared and not yet given their dispatcher.
_PENDING: list["Kernel"] = []
#: Held while binding, so that a thread never sees a kernel half bound.
_LOCK = threading.RLock()


class Kernel:
    """A function that :func:`bind` compiles lazily with ``numba.njit(*args, **options)``;
    calling it or reading a dispatcher attribute (``signatures``, ``targetoptions``...)
    binds first. ``py_func`` is the Python function, as on a dispatcher."""

    def __init__(self, py_func: Callable, args: tuple, options: dict) -> None:
        functools.update_wrapper(self, py_func)
        self.py_func = py_func
        self.args = args
        self.options = options
        self.dispatcher = None

    def __call__(self, *args, **kwargs):
        if self.dispatcher is None:
            bind()
        return self.dispatcher(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name == "dispatcher":
            raise AttributeError(name)
        if self.dispatcher is None:
            bind()
        return getattr(self.dispatcher, name)

    @property
    def _numba_type_(self):
        """How numba types a kernel that another name still holds (a user's module that
        imported it before the first call): as its dispatcher."""
        from numba.core import types

        if self.dispatcher is None:
            bind()
        return types.Dispatcher(self.dispatcher)

    def __repr__(self) -> str:
        return f"<ddpkit kernel {self.__module__}.{self.__qualname__}>"


def njit(*args, **options) -> Callable[[Callable], Kernel]:
    """``numba.njit(*args, **options)`` applied at the first call of a kernel instead of at
    import (decorator with arguments only: ``@njit(cache=True)``)."""
    if args and callable(args[0]):
        raise TypeError("njit: use it with arguments, e.g. @njit(cache=True)")

    def declare(py_func: Callable) -> Kernel:
        kernel = Kernel(py_func, args, options)
        with _LOCK:
            _PENDING.append(kernel)
        return kernel
    return declare


def bind() -> None:
    """Import numba and give every kernel declared so far its dispatcher, replacing the
    kernels by their dispatchers in the globals of ddpkit's loaded modules (numba
    resolves a kernel's callees there when it types it)."""
    with _LOCK:
        if not _PENDING:
            return
        import numba

        pending = list(_PENDING)
        _PENDING.clear()
        for kernel in pending:
            kernel.dispatcher = numba.njit(*kernel.args, **kernel.options)(kernel.py_func)
        for name, module in list(sys.modules.items()):
            if name != "ddpkit" and not name.startswith("ddpkit."):
                continue
            for attr, value in list(vars(module).items()):
                if isinstance(value, Kernel) and value.dispatcher is not None:
                    setattr(module, attr, value.dispatcher)
