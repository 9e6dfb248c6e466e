"""Cart-pole swing-up with ILQR: iteration table, outcome, closed loop, convergence plot.

    python scripts/cartpole_swingup.py [--plot cartpole_convergence.png] [--weights seed]
"""

import argparse

from ddpkit.demo import cartpole_demo

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plot", default="cartpole_convergence.png", help="PNG file")
    parser.add_argument("--weights", choices=["upright", "seed"], default="upright")
    args = parser.parse_args()
    cartpole_demo(plot=args.plot, weights=args.weights)
