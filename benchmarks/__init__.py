"""The benchmark against Crocoddyl and Crocoddyl's builds of the reference problems.

Not part of the installed package: it runs from a source checkout
(``python scripts/bench.py``, or ``ddpkit bench`` from an editable install).
"""
