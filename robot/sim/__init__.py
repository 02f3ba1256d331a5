"""The simulator: worlds, a Warp-rendered camera and a simulated ExaBot.

>>> from robot.sim import Simulation
>>> sim = Simulation("campus", seed=0)          # doctest: +SKIP
>>> frame = sim.camera()                          # (240, 320, 3) uint8   # doctest: +SKIP
>>> sim.step(Command(0.3, 0.0), 1 / 15)           # doctest: +SKIP

Names are imported lazily so that ``import robot.sim`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "Simulation": "robot.sim.simulation",
    "Pedestrians": "robot.sim.simulation",
    "World": "robot.sim.world",
    "WorldSpec": "robot.sim.world",
    "Appearance": "robot.sim.world",
    "Route": "robot.sim.world",
    "SEASONS": "robot.sim.world",
    "available_worlds": "robot.sim.world",
    "build_world": "robot.sim.world",
    "load_world": "robot.sim.world",
    "Camera": "robot.sim.camera",
    "CameraConfig": "robot.sim.camera",
    "OdometryErrorModel": "robot.sim.odometry_error",
    "OdometryErrorProcess": "robot.sim.odometry_error",
    "pose_right_of": "robot.sim.offset",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'robot.sim' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
