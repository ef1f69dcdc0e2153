"""MuJoCo simulation of the paper's rope scene (section V-A)."""

from ropedreamer_core.sim.scene import RopeSceneConfig, build_scene_xml
from ropedreamer_core.sim.simulator import (
    MotionConfig,
    RopeSimulator,
    SimulationUnstable,
)

__all__ = [
    "MotionConfig",
    "RopeSceneConfig",
    "RopeSimulator",
    "SimulationUnstable",
    "build_scene_xml",
]
