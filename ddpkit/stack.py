"""Stacks of nodes, and the one adapter between a model's per-node and batch forms.

Everything is evaluated on stacks: a :class:`Stack` holds n nodes' arrays with a leading
node axis (``Fx`` of shape (n, ndx, ndx)), the stacks of its parts (a cost sum's inside a
dynamics model's) and scratch shared by its nodes. A node's data is a :class:`Row`: its
arrays are views into the stack (``row.Fx`` is ``stack.Fx[i]``), its scalars read and write
one entry (``row.cost``). A single node is a batch of one.

A model family (:class:`OnePath`) names its method pairs, such as ``calc`` and
``calc_batch``. A class writes one form of each pair and the other is derived once, when
the class is defined: a batch method from a per-node one loops over the rows; a per-node
method from a batch one runs the batch on the node's one-row view of its stack.
"""

from __future__ import annotations

import numpy as np

_ARRAY, _SCALAR, _STACK = 0, 1, 2


class Stack:
    """n nodes' arrays, nested stacks and shared scratch.

    ``Stack(n, Fx=(ndx, ndx), cost=())`` allocates zeros of shape (n, ndx, ndx) and (n,);
    a field may also be given as an existing array with n rows (a view into a caller's
    stack) or as a Stack of n nodes. Attributes set otherwise are scratch shared by the
    nodes (a ``pinocchio.Data`` workspace, a factorisation).
    """

    def __init__(self, n: int, **fields) -> None:
        self.n = int(n)
        self._kinds: dict[str, int] = {}
        self._rows: list | None = None
        self._row_class = None  # made with the rows, when first asked for
        for name, value in fields.items():
            self.add(name, value)

    def add(self, name: str, value) -> None:
        """Declare the per-node field ``name``: a shape (zeros), an array with n rows, or
        a Stack of n nodes."""
        if isinstance(value, tuple):
            value = np.zeros((self.n,) + value)
        if isinstance(value, Stack):
            kind = _STACK
            if value.n != self.n:
                raise ValueError(f"{name}: a stack of {value.n} nodes, expected {self.n}")
        else:
            if not isinstance(value, np.ndarray) or value.ndim == 0 or len(value) != self.n:
                raise ValueError(f"{name}: expected an array with {self.n} rows, "
                                 f"got {getattr(value, 'shape', type(value).__name__)}")
            kind = _SCALAR if value.ndim == 1 else _ARRAY
        self._kinds[name] = kind
        setattr(self, name, value)
        if self._row_class is not None:
            setattr(self._row_class, name, _field(self.__dict__, name, kind))

    @property
    def fields(self) -> tuple[str, ...]:
        """The names of the per-node fields."""
        return tuple(self._kinds)

    def rows(self, start: int, stop: int) -> "Stack":
        """Nodes start..stop as a stack of views (shared scratch shared)."""
        view = Stack.__new__(Stack)
        view.__dict__.update(self.__dict__)
        # The view's nodes are this stack's rows (same memory), so they keep their scratch.
        view.n, view._rows, view._kinds = stop - start, self.nodes[start:stop], dict(self._kinds)
        view._row_class = None  # the view's nodes are this stack's rows
        for name, kind in self._kinds.items():
            value = self.__dict__[name]
            view.__dict__[name] = (value.rows(start, stop) if kind == _STACK
                                   else value[start:stop])
        return view

    def row(self, i: int) -> "Row":
        """Node i's data: the same object at every call, so a node keeps its scratch."""
        return self.nodes[i]

    @property
    def nodes(self) -> list:
        """Every node's :class:`Row`, made once."""
        if self._rows is None:
            fields = self.__dict__
            self._row_class = type("Row", (Row,), {name: _field(fields, name, kind)
                                                   for name, kind in self._kinds.items()})
            self._rows = [self._row_class(self, k) for k in range(self.n)]
        return self._rows


class Row:
    """Node ``i`` of a stack: its fields read through to the stack (views and floats),
    other attributes are the node's own scratch. A field cannot be rebound: the solver
    reads the stack, so ``data.Fx = M`` would silently leave its copy unchanged; write in
    place (``data.Fx[:] = M``) instead.

    Each stack gives its rows a class of their own whose fields are properties (so that
    writing a node's scratch, ``rdata.J = ...``, costs a plain attribute store)."""

    __slots__ = ("_stack", "_i", "__dict__")

    def __init__(self, stack: Stack, i: int) -> None:
        self._stack, self._i = stack, i

    def __getattr__(self, name: str):
        return getattr(self._stack, name)  # scratch shared by the stack's nodes

    def one(self) -> Stack:
        """This node as a stack of one (views), made once: the per-node form of a batch
        method runs on it."""
        view = self.__dict__.get("_one")
        if view is None:
            view = self.__dict__["_one"] = self._stack.rows(self._i, self._i + 1)
        return view

    @property
    def stack(self) -> Stack:
        """The stack this node belongs to."""
        return self._stack

    @property
    def index(self) -> int:
        """This node's index in its stack."""
        return self._i


def _field(fields: dict, name: str, kind: int) -> property:
    """The property through which a row reads (and for a scalar writes) the field ``name``
    of its stack's ``fields`` (the stack's __dict__, where a re-layout may replace it)."""
    if kind == _SCALAR:
        def get(row):
            return float(fields[name][row._i])

        def put(row, value):
            fields[name][row._i] = value
    else:
        if kind == _STACK:
            def get(row):
                return fields[name].row(row._i)
        else:
            def get(row):
                return fields[name][row._i]

        def put(row, value):
            if not _same_view(value, get(row)):
                raise AttributeError(
                    f"{name}: a node's {name} is a view into its stack (what the solver "
                    f"reads); write it in place, data.{name}[:] = ..., instead of "
                    "rebinding it")
            # else an augmented assignment (data.Fx *= 2) has written in place
    return property(get, put)


def _same_view(a, b) -> bool:
    """True when ``a`` is the array ``b`` views (the result of ``b *= ...``)."""
    return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape
            and a.strides == b.strides
            and a.__array_interface__["data"][0] == b.__array_interface__["data"][0])


def _batch_arg(a):
    return None if a is None else np.asarray(a)[None]


def _node_arg(a, i):
    return None if a is None else a[i]


def node_from_batch(batch):
    """The per-node method that runs ``batch`` on the node's stack of one."""
    def node(self, data: Row, *args, **kwargs):
        return batch(self, data.one(), *map(_batch_arg, args), **kwargs)
    node.__doc__ = f"The node form of :meth:`{batch.__name__}` (a batch of one)."
    node.derived = True
    return node


def batch_from_node(node):
    """The batch method that runs ``node`` on every row of the stack."""
    def batch(self, stack: Stack, *args, **kwargs):
        for i in range(stack.n):
            node(self, stack.row(i), *(_node_arg(a, i) for a in args), **kwargs)
    batch.__doc__ = f"The batch form of :meth:`{node.__name__}` (a loop over the nodes)."
    batch.derived = True
    return batch


def inherited_unless(cls, written: frozenset, uses: set, name: str, default) -> None:
    """Reset ``cls.name`` to ``default`` when ``cls`` rewrites a method of ``uses`` but not
    ``name`` itself: an inherited kernel or claim (a compiled rollout, exact Hessians)
    describes the parent's equations, not the subclass's."""
    if written & uses and name not in cls.__dict__:
        setattr(cls, name, default)


class OnePath:
    """Base of a model family whose method pairs ``PAIRS`` = ((per-node name, batch name),
    ...) are each written once: a class defining one form of a pair gets the other derived
    when it is defined; defining both is a TypeError. The family's base class (the one that
    sets ``PAIRS``) declares both forms as abstract. :meth:`defined` is a hook run for each
    subclass, with the names of the methods of ``PAIRS`` that it wrote."""

    PAIRS: tuple[tuple[str, str], ...] = ()

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        own = cls.__dict__
        if "PAIRS" in own:
            return  # the family's base
        written = []
        for node, batch in cls.PAIRS:
            if node in own and batch in own:
                raise TypeError(f"{cls.__name__} defines both {node} and {batch}: write one "
                                f"form, the other is derived from it (a node is a batch of "
                                f"one)")
            if node in own:
                setattr(cls, batch, batch_from_node(own[node]))
                written.append(node)
            elif batch in own:
                setattr(cls, node, node_from_batch(own[batch]))
                written.append(batch)
        cls.defined(frozenset(written))

    @classmethod
    def defined(cls, written: frozenset) -> None:
        """Run once when a subclass is defined; ``written`` names the methods of ``PAIRS``
        that it wrote itself (the family then drops inherited kernels and claims, such as
        a compiled rollout, that would bypass them)."""
