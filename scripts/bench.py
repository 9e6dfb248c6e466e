#!/usr/bin/env python
"""ddpkit against Crocoddyl on the reference problems (docs/problems.md): see benchmarks/bench.py.

    python scripts/bench.py [--problems panda quadrotor cartpole] [--repeat 7]
                            [--scaling | --no-scaling] [--quick] [--json FILE]

Crocoddyl is optional; install it beside ddpkit with `pip install crocoddyl==3.2.1 pin==4.0.0`.
"""

import os
import sys
from pathlib import Path

# One BLAS/OpenMP thread, set before numpy is imported (ddpkit imports it).
for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
