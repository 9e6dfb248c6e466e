"""A float attribute kept in a one-element array, so that a stack over nodes can own it."""

from __future__ import annotations


class ScalarSlot:
    """``obj.name`` reads and writes ``obj._name[0]`` (a view into a stack, or its own
    one-element array)."""

    def __set_name__(self, owner, name: str) -> None:
        self.slot = "_" + name

    def __get__(self, obj, objtype=None):
        return self if obj is None else float(getattr(obj, self.slot)[0])

    def __set__(self, obj, value: float) -> None:
        getattr(obj, self.slot)[0] = value
