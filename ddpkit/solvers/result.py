"""What a solve returns: the trajectory, the feedback policy and a per-iteration history."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: History columns: name, header, format.
COLUMNS = (
    ("cost", "cost", "{:>16.10e}"),
    ("stop", "stop", "{:>9.2e}"),
    ("qu_inf", "|Qu|inf", "{:>9.2e}"),
    ("kkt", "KKT", "{:>9.2e}"),
    ("alpha", "alpha", "{:>9.3g}"),
    ("mu", "mu", "{:>9.2e}"),
    ("gaps", "|gaps|", "{:>9.2e}"),
    ("active", "active", "{:>6d}"),
)


@dataclass
class History:
    """One row per backward pass, the last one at the returned iterate (at the one before
    it after ``solve(check_last=False)`` spent its iterations).

    Row i holds the iterate's ``cost``, its ``stop`` (|d1 + d2/2|, the expected change of
    a full step), ``qu_inf`` (max |Qu|) and ``kkt`` (the KKT residual's control part, max
    |Lu + Fu' lam|, see ``SolverDDPFamily.kkt_norm``), the ``mu`` of its backward pass, the
    largest ``gaps`` entry, the number of ``active`` bounds, and the step ``alpha``
    accepted from it (0 when the line search failed, and on the last row)."""

    cost: list = field(default_factory=list)
    stop: list = field(default_factory=list)
    qu_inf: list = field(default_factory=list)
    kkt: list = field(default_factory=list)
    alpha: list = field(default_factory=list)
    mu: list = field(default_factory=list)
    gaps: list = field(default_factory=list)
    active: list = field(default_factory=list)

    #: The columns of this kind of history: (name, header, format).
    COLUMNS = COLUMNS

    def append(self, **row) -> None:
        """Add a row given as one keyword per column."""
        for name, _, _ in self.COLUMNS:
            getattr(self, name).append(row[name])

    def __len__(self) -> int:
        return len(self.cost)

    def as_arrays(self) -> dict:
        """Every column as a numpy array."""
        return {name: np.asarray(getattr(self, name)) for name, _, _ in self.COLUMNS}

    @classmethod
    def header(cls) -> str:
        """The header line of :meth:`table`."""
        widths = {"cost": 16, "active": 6, "outer": 5, "qp_iters": 5}
        return "iter " + " ".join(f"{h:>{widths.get(n, 9)}}" for n, h, _ in cls.COLUMNS)

    def row(self, i: int) -> str:
        """Row ``i`` as a line of :meth:`table`."""
        cells = [fmt.format(getattr(self, name)[i]) for name, _, fmt in self.COLUMNS]
        return f"{i:>4} " + " ".join(cells)

    def table(self) -> str:
        """The whole history as the text table that ``verbose=True`` prints."""
        return "\n".join([self.header()] + [self.row(i) for i in range(len(self))])


#: The columns a constrained solve adds: the largest constraint violation, the penalty
#: and the number of multiplier updates so far.
CONSTRAINED_COLUMNS = (
    ("violation", "|viol|", "{:>9.2e}"),
    ("rho", "rho", "{:>9.2e}"),
    ("outer", "outer", "{:>5d}"),
)


@dataclass
class ConstrainedHistory(History):
    """A :class:`History` whose ``kkt`` column is the whole KKT residual of the
    constrained problem (the gradient of the Lagrangian with the constraints'
    multipliers, and the complementarity: :mod:`ddpkit.solvers.kkt`), with, per row,
    the iterate's largest constraint ``violation`` (inf-norm), the penalty ``rho`` of the
    augmented Lagrangian and the number of ``outer`` (multiplier or penalty) updates
    made before it."""

    COLUMNS = COLUMNS + CONSTRAINED_COLUMNS

    violation: list = field(default_factory=list)
    rho: list = field(default_factory=list)
    outer: list = field(default_factory=list)


#: The columns an SQP solve adds: the largest constraint violation, the penalty of its
#: l1 merit and the interior point's Newton steps on the iterate's QP.
SQP_COLUMNS = (
    ("violation", "|viol|", "{:>9.2e}"),
    ("penalty", "penalty", "{:>9.2e}"),
    ("qp_iters", "QP", "{:>5d}"),
)


@dataclass
class SQPHistory(History):
    """A :class:`History` of :class:`~ddpkit.solvers.sqp.SQP`: its ``kkt`` column is the
    whole KKT residual, as :class:`ConstrainedHistory`'s; per row also the iterate's
    largest constraint ``violation`` (inf-norm), the ``penalty`` of the l1 merit its line
    search used and the Newton steps ``qp_iters`` of its QP. Its ``stop`` is the cost's
    first-order change along the QP's step, ``mu`` the backward pass's regularisation;
    ``qu_inf`` (no Qu here) is inf and ``active`` 0."""

    COLUMNS = COLUMNS + SQP_COLUMNS

    violation: list = field(default_factory=list)
    penalty: list = field(default_factory=list)
    qp_iters: list = field(default_factory=list)


@dataclass
class SolverResult:
    """Outcome of ``solver.solve``.

    ``xs`` (N+1, nx) and ``us`` (N, nu) are the best iterate; ``k`` (N, nu) and
    ``K`` (N, nu, ndx) the feedforward and feedback terms of the backward pass at that
    iterate (the previous one after ``solve(check_last=False)`` spent its iterations),
    so that ``u = us[k] + K[k] @ (x ⊖ xs[k])`` is the local optimal policy;
    ``cost`` its cost, ``iterations`` the number of iterations (a backward pass and a line
    search, accepted or not; the final backward pass does not count), ``converged`` and
    ``status`` why it stopped, ``history`` the per-iteration record, ``solve_time`` seconds.
    When the nodes have different control sizes (an impulse node has none), ``us``, ``k``
    and ``K`` are lists of each node's arrays (Crocoddyl's convention).

    A constrained solver (:class:`~ddpkit.solvers.auglag.AugLagDDP`) also gives the
    ``multipliers`` of the constraints (a list of N+1 arrays, node k's of its ng_k rows:
    positive where an upper bound binds, negative where a lower one does), the largest
    constraint ``violation`` and the ``kkt`` residual at the returned iterate, and a
    :class:`ConstrainedHistory`; the unconstrained solvers leave them None.
    """

    xs: np.ndarray
    us: np.ndarray
    k: np.ndarray
    K: np.ndarray
    cost: float
    iterations: int
    converged: bool
    status: str
    history: History
    solve_time: float
    gaps: float = 0.0
    multipliers: list | None = None
    violation: float | None = None
    kkt: float | None = None

    _ARRAYS = ("xs", "us", "K", "k")
    _SCALARS = ("cost", "iterations", "converged", "status", "solve_time", "gaps")
    _CONSTRAINED = ("violation", "kkt")

    def to_dict(self) -> dict:
        """Every field as JSON-ready values: the arrays as nested lists, the history as
        one list per column."""
        data = {name: getattr(self, name) for name in self._SCALARS}
        data.update(cost=float(self.cost), gaps=float(self.gaps),
                    converged=bool(self.converged), iterations=int(self.iterations))
        data.update({name: _to_lists(getattr(self, name)) for name in self._ARRAYS})
        data["history"] = {name: np.asarray(column).tolist()
                           for name, column in self.history.as_arrays().items()}
        if self.multipliers is not None:
            data["multipliers"] = _to_lists(self.multipliers)
            data.update({name: float(getattr(self, name)) for name in self._CONSTRAINED})
        return data

    def save(self, path, **extra) -> Path:
        """Write the result as JSON (with ``extra`` keys, such as the problem's name);
        :meth:`load` reads it back."""
        path = Path(path)
        path.write_text(json.dumps({**extra, **self.to_dict()}))
        return path

    @classmethod
    def load(cls, path) -> "SolverResult":
        """A result written by :meth:`save` or by ``ddpkit solve --json``."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"path: no such file {str(path)!r}")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"path: {path} is not JSON ({exc})") from None
        missing = [n for n in cls._ARRAYS + cls._SCALARS + ("history",) if n not in data]
        if missing:
            raise ValueError(f"path: {path} is not a saved SolverResult (no {missing})")
        constrained = "multipliers" in data
        kind = ConstrainedHistory if constrained else History
        history = kind(**{name: list(data["history"].get(name, []))
                          for name, _, _ in kind.COLUMNS})
        extra = {}
        if constrained:
            extra = {name: data.get(name) for name in cls._CONSTRAINED}
            extra["multipliers"] = [np.array(m, dtype=float) for m in data["multipliers"]]
        return cls(**{name: _from_lists(data[name]) for name in cls._ARRAYS},
                   **{name: data[name] for name in cls._SCALARS}, history=history, **extra)

    def __repr__(self) -> str:
        constrained = ("" if self.multipliers is None else
                       f", violation={self.violation:.2e}, kkt={self.kkt:.2e}")
        return (f"SolverResult(cost={self.cost:.10g}, iterations={self.iterations}, "
                f"converged={self.converged}{constrained}, status={self.status!r})")


def _to_lists(a) -> list:
    """An array, or a list of each node's arrays, as nested lists."""
    if isinstance(a, list):
        return [np.asarray(row).tolist() for row in a]
    return np.asarray(a).tolist()


def _from_lists(values):
    """:func:`_to_lists` undone: one array, or a list of arrays where the rows differ in
    size (an empty feedback row keeps the width of the others)."""
    try:
        return np.array(values, dtype=float)
    except ValueError:  # ragged: nodes with different control sizes
        rows = [np.array(row, dtype=float) for row in values]
        width = next((r.shape[1:] for r in rows if r.ndim > 1), None)
        return [r.reshape((0,) + width) if width and r.size == 0 else r for r in rows]
