"""Sweeps: a builder's keyword sets, solved many at once, written to one HDF5 dataset.

A sweep is described by a small TOML file::

    builder = "quadrotor"          # a builder of ddpkit.problems
    solver = "FDDP"
    [options]                      # the solver's and solve()'s options
    maxiter = 200
    [grid]                         # every combination of these builder keywords
    dt = [0.02, 0.03]
    [random]                       # and/or `count` draws of a generator seeded with `seed`
    seed = 1
    count = 100
    target = { low = [-1, -1, 0.5], high = [1, 1, 1.5] }   # uniform in a box
    x0 = { tangent = 0.3 }         # dx0 = uniform(-0.3, 0.3) (ndx): x0 ⊕ dx0

Tasks are the grid's combinations (in the grid's order), each with every random draw.
The dataset (HDF5, the format learning code reads with h5py, PyTorch or JAX loaders alike)
holds one row per task: ``xs`` (M, N+1, nx), ``us``, ``k``, ``K``, ``cost``,
``iterations``, ``converged``, ``status``, ``params`` (JSON) and ``done``. Its arrays are
allocated in full when the file is made, so writing a finished solve only fills its rows
and then sets ``done``: a sweep killed at any point keeps every finished solve, and running
it again solves only the rest (the same spec is checked), giving the same file contents.
"""

from __future__ import annotations

import itertools
import json
import tomllib
from pathlib import Path

import numpy as np

from ddpkit import problems as builders
from ddpkit.batch import FailedSolve, solve_many, solver_class

#: The bytes a row keeps of a solve's status message.
STATUS_BYTES = 256
BUILDERS = ("cartpole_swingup", "panda_reaching", "quadrotor")


def load_spec(source) -> dict:
    """A sweep spec from a TOML file's path or a dict, checked."""
    if isinstance(source, dict):
        spec = dict(source)
    else:
        path = Path(source)
        if not path.is_file():
            raise ValueError(f"spec: no such file {str(path)!r}")
        try:
            spec = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"spec: {path} is not valid TOML ({exc})") from None
    unknown = set(spec) - {"builder", "solver", "options", "grid", "random"}
    if unknown:
        raise ValueError(f"spec: unknown key(s) {sorted(unknown)}, expected builder, "
                         "solver, options, grid, random")
    if spec.get("builder") not in BUILDERS:
        raise ValueError(f"spec.builder: expected one of {list(BUILDERS)}, "
                         f"got {spec.get('builder')!r}")
    solver_class(spec.setdefault("solver", "FDDP"))
    for key in ("options", "grid", "random"):
        if not isinstance(spec.setdefault(key, {}), dict):
            raise ValueError(f"spec.{key}: expected a table, got {spec[key]!r}")
    for name, values in spec["grid"].items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"spec.grid.{name}: expected a non-empty list of values")
    if "N" in spec["grid"] or "N" in spec["random"]:
        raise ValueError("spec: N cannot vary within one dataset (its arrays are stacked)")
    random = spec["random"]
    if random:
        count, seed = random.get("count"), random.get("seed")
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ValueError(f"spec.random.count: expected a positive integer, got {count!r}")
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ValueError(f"spec.random.seed: expected an integer, got {seed!r}")
        for name, draw in random.items():
            if name not in ("count", "seed") and not _is_draw(name, draw):
                raise ValueError(f"spec.random.{name}: expected {{low = ..., high = ...}}"
                                 + (" or {tangent = scale}" if name == "x0" else ""))
    return spec


def _is_draw(name: str, draw) -> bool:
    if not isinstance(draw, dict):
        return False
    if name == "x0" and set(draw) == {"tangent"}:
        return isinstance(draw["tangent"], (int, float)) and draw["tangent"] >= 0
    return set(draw) == {"low", "high"} and np.shape(draw["low"]) == np.shape(draw["high"])


def tasks(spec: dict, ndx: int) -> list[dict]:
    """The sweep's keyword sets, in a fixed order: the grid's combinations, each with
    every random draw (from a generator seeded with ``seed``, so a rerun draws the same);
    a tangent draw of x0 is a ``dx0`` of ``ndx`` numbers."""
    grid = spec["grid"]
    combos = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
    random = dict(spec["random"])
    if not random:
        return combos
    rng = np.random.default_rng(random.pop("seed"))
    count = random.pop("count")
    draws = [{("dx0" if "tangent" in draw else name): _draw(rng, draw, ndx)
              for name, draw in random.items()} for _ in range(count)]
    return [{**combo, **draw} for combo in combos for draw in draws]


def _draw(rng: np.random.Generator, draw: dict, ndx: int):
    if "tangent" in draw:
        return rng.uniform(-draw["tangent"], draw["tangent"], ndx).tolist()
    low, high = np.asarray(draw["low"], float), np.asarray(draw["high"], float)
    value = rng.uniform(low, high)
    return value.tolist() if value.ndim else float(value)


def run(spec, out, executor="processes", workers: int | None = None,
        progress: bool | None = None) -> Path:
    """Run the sweep ``spec`` (a TOML path or a dict) into the HDF5 file ``out``, solving
    only the tasks that it does not hold yet; returns the file's path."""
    import h5py

    spec = load_spec(spec)
    out = Path(out)
    if not out.parent.is_dir():
        raise ValueError(f"out: the directory {str(out.parent)!r} does not exist")
    builder = getattr(builders, spec["builder"])
    first = builder(**{k: v[0] for k, v in spec["grid"].items()})
    params = tasks(spec, first.ndx)
    text = json.dumps(spec, sort_keys=True)
    if not out.exists():
        _create(out, text, first, params)
    with h5py.File(out, "r") as f:
        if f.attrs["spec"] != text:
            raise ValueError(f"out: {out} holds another sweep (its spec differs)")
        todo = np.flatnonzero(~f["done"][:])
    with h5py.File(out, "r+") as f:
        def write(index: int, result) -> None:
            _write(f, int(todo[index]), result)

        solve_many(builder, spec["solver"], executor, workers, progress=progress,
                   params=[params[i] for i in todo],
                   on_result=write, **spec["options"])
    return out


def _create(out: Path, text: str, first, params: list[dict]) -> None:
    """The file with every array allocated in full (so that writing a row changes no
    metadata), written under a temporary name and renamed when complete; ``first`` a
    problem of the sweep (its sizes)."""
    import h5py

    M, N, nx, nu, ndx = len(params), first.N, first.nx, first.nu, first.ndx
    texts = [json.dumps(p, sort_keys=True).encode() for p in params]
    tmp = out.with_name(out.name + ".partial")
    with h5py.File(tmp, "w") as f:
        f.attrs["spec"] = text
        for name, shape, dtype in (("xs", (M, N + 1, nx), float), ("us", (M, N, nu), float),
                                   ("k", (M, N, nu), float), ("K", (M, N, nu, ndx), float),
                                   ("cost", (M,), float), ("iterations", (M,), np.int64),
                                   ("converged", (M,), bool), ("done", (M,), bool),
                                   ("status", (M,), f"S{STATUS_BYTES}")):
            f.create_dataset(name, data=np.zeros(shape, dtype))
        f.create_dataset("params", data=np.array(texts, dtype=f"S{max(map(len, texts))}"))
    tmp.replace(out)


def _write(f, row: int, result) -> None:
    if isinstance(result, FailedSolve):
        f["status"][row] = result.status.encode()[:STATUS_BYTES]
    else:
        for name in ("xs", "us", "k", "K"):
            f[name][row] = _padded(getattr(result, name), f[name].shape[1:])
        f["cost"][row], f["iterations"][row] = result.cost, result.iterations
        f["converged"][row] = result.converged
        f["status"][row] = result.status.encode()[:STATUS_BYTES]
    f.flush()
    f["done"][row] = True  # last: a row is valid once done says so
    f.flush()


def _padded(value, shape: tuple) -> np.ndarray:
    """A result's array, or its list of each node's arrays (nodes with different control
    sizes), as one zero-padded array of ``shape``."""
    if not isinstance(value, list):
        return value
    out = np.zeros(shape)
    for k, row in enumerate(value):
        out[(k,) + tuple(slice(0, n) for n in np.shape(row))] = row
    return out


def load(path) -> dict:
    """A dataset as a dict of arrays: ``xs`` ``us`` ``k`` ``K`` ``cost`` ``iterations``
    ``converged`` ``done``, ``status`` (list of str), ``params`` (list of dict) and
    ``spec`` (dict)."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"path: no such dataset {str(path)!r}")
    with h5py.File(path, "r") as f:
        data = {name: f[name][:] for name in ("xs", "us", "k", "K", "cost", "iterations",
                                              "converged", "done")}
        data["status"] = [s.decode() for s in f["status"][:]]
        data["params"] = [json.loads(p) for p in f["params"][:]]
        data["spec"] = json.loads(f.attrs["spec"])
    return data
