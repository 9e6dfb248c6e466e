"""The reference problems under every solver: iterations and final cost, written to or
compared with a JSON file (a refactoring must leave them unchanged).

    python scripts/check_results.py --write results.json   # record
    python scripts/check_results.py --compare results.json # exit 1 on any change
"""

from __future__ import annotations

import argparse
import json
import sys

import ddpkit as dk
from ddpkit import problems

SOLVERS = {"ILQR": dk.ILQR, "FDDP": dk.FDDP, "DDP": dk.DDP, "BoxDDP": dk.BoxDDP,
           "BoxFDDP": dk.BoxFDDP}

#: (name, builder, solvers, maxiter)
CASES = [
    ("panda", lambda: problems.panda_reaching(), ("ILQR", "FDDP"), 100),
    ("panda-bounded", lambda: problems.panda_reaching(bounded=True), ("BoxDDP", "BoxFDDP"), 100),
    ("panda-rk4", lambda: problems.panda_reaching(integrator="rk4"), ("FDDP",), 100),
    ("panda-ddp", lambda: problems.panda_reaching(N=20), ("DDP",), 20),
    ("quadrotor", lambda: problems.quadrotor(), ("ILQR", "FDDP", "DDP"), 200),
    ("quadrotor-bounded", lambda: problems.quadrotor(bounded=True), ("BoxDDP", "BoxFDDP"), 200),
    ("quadrotor-euler", lambda: problems.quadrotor(integrator="euler"), ("FDDP",), 200),
    ("cartpole", lambda: problems.cartpole_swingup(), ("ILQR", "FDDP", "DDP"), 300),
    ("cartpole-bounded", lambda: problems.cartpole_swingup(u_bound=10.0), ("BoxDDP", "BoxFDDP"),
     300),
    ("cartpole-euler", lambda: problems.cartpole_swingup(integrator="euler"), ("FDDP",), 300),
]


def run() -> dict:
    out = {}
    for name, build, solvers, maxiter in CASES:
        for solver in solvers:
            result = SOLVERS[solver](build()).solve(maxiter=maxiter)
            out[f"{name}/{solver}"] = dict(iterations=result.iterations, cost=result.cost,
                                           converged=bool(result.converged))
            print(f"{name:>18} {solver:>8} {result.iterations:4d} {result.cost:.12g}",
                  flush=True)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", metavar="FILE")
    group.add_argument("--compare", metavar="FILE")
    parser.add_argument("--rtol", type=float, default=1e-10)
    args = parser.parse_args()
    results = run()
    if args.write:
        with open(args.write, "w") as f:
            json.dump(results, f, indent=1)
        return 0
    with open(args.compare) as f:
        reference = json.load(f)
    bad = 0
    for key, ref in reference.items():
        new = results.get(key)
        if new is None:
            print(f"{key}: missing")
            bad += 1
            continue
        rel = abs(new["cost"] - ref["cost"]) / max(1e-300, abs(ref["cost"]))
        if new["iterations"] != ref["iterations"] or rel > args.rtol:
            print(f"{key}: iterations {ref['iterations']} -> {new['iterations']}, "
                  f"cost {ref['cost']!r} -> {new['cost']!r} (rel {rel:.1e})")
            bad += 1
    print(f"{len(reference) - bad} unchanged, {bad} changed")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
