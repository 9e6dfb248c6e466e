"""Shared fixtures: robot models from example-robot-data, loaded once per session; the
checkout's root on sys.path for benchmarks/."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

# The benchmark package (benchmarks/, not installed) imports from the checkout's root;
# appended, so that the ddpkit under test stays the one sys.path already finds.
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.append(str(ROOT))


@functools.lru_cache(maxsize=None)
def robot_model(name: str) -> pin.Model:
    """Pinocchio model of a robot; Panda with its fingers locked (docs/problems.md, Panda reaching)."""
    import example_robot_data as erd

    robot = erd.load(name)
    if name != "panda":
        return robot.model
    model = robot.model
    locked = [model.getJointId(j) for j in ("panda_finger_joint1", "panda_finger_joint2")]
    return pin.buildReducedModel(model, locked, model.referenceConfigurations["default"])


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
