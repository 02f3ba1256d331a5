"""The simulator: worlds, a Warp-rendered camera and a simulated ExaBot.

>>> from exanav.robot.sim import Simulation
>>> sim = Simulation("campus", seed=0)          # doctest: +SKIP
>>> frame = sim.camera()                          # (240, 320, 3) uint8   # doctest: +SKIP
>>> sim.step(Command(0.3, 0.0), 1 / 15)           # doctest: +SKIP

Names are imported lazily so that ``import exanav.robot.sim`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "Simulation": "exanav.robot.sim.simulation",
    "Pedestrians": "exanav.robot.sim.simulation",
    "World": "exanav.robot.sim.world",
    "WorldSpec": "exanav.robot.sim.world",
    "Appearance": "exanav.robot.sim.world",
    "Route": "exanav.robot.sim.world",
    "SEASONS": "exanav.robot.sim.world",
    "available_worlds": "exanav.robot.sim.world",
    "build_world": "exanav.robot.sim.world",
    "load_world": "exanav.robot.sim.world",
    "Camera": "exanav.robot.sim.camera",
    "CameraConfig": "exanav.robot.sim.camera",
    "OdometryErrorModel": "exanav.robot.sim.odometry_error",
    "OdometryErrorProcess": "exanav.robot.sim.odometry_error",
    "pose_right_of": "exanav.robot.sim.offset",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'exanav.robot.sim' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
