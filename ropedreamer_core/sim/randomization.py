"""Physics of other ropes: domain randomisation ranges, and named overrides for other worlds.

Each trajectory of a randomised dataset (``ropedreamer generate --randomize``) is simulated with
its own draw from :data:`RANGES`, seeded by the trajectory and its attempt (never by the worker),
and the draw is recorded in its shard and in the manifest. The actions are drawn from the same
stream as without ``--randomize``, so a randomised dataset replays the paper's dataset's plans
under other physics. The paper's scene stays the default.

The ranges span what differs between implementations of the same nominal scene and between
real ropes of this size (docs/randomization.md explains each). Lengths in metres, time in
seconds; ``log`` ranges are drawn uniformly in log space, ``integer`` ones as whole numbers.

An override (``--set scene.floor_friction=0.4``) replaces one field of the scene or of the
motion for a whole dataset: the way to build the "other worlds" of a transfer table, outside the
ranges a model was trained on.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Iterable, Mapping

import numpy as np

from ropedreamer_core.sim.scene import RopeSceneConfig
from ropedreamer_core.sim.simulator import MotionConfig

PHYSICS_STREAM = 0x9A7
"""Separates a trajectory's physics draw from its actions' random stream."""


@dataclasses.dataclass(frozen=True)
class PhysicsRange:
    """One randomised field, ``scene.<field>`` or ``motion.<field>``, drawn from [low, high]."""

    name: str
    low: float
    high: float
    scale: str = "linear"
    """``linear``, ``log`` (uniform in log space) or ``integer``."""
    why: str = ""

    def draw(self, rng: np.random.Generator) -> float | int:
        if self.scale == "log":
            return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))
        if self.scale == "integer":
            return int(rng.integers(int(self.low), int(self.high) + 1))
        return float(rng.uniform(self.low, self.high))


RANGES: tuple[PhysicsRange, ...] = (
    PhysicsRange("scene.joint_stiffness", 0.0025, 0.01, "log", "bending stiffness: x0.5 to x2 of the paper's 0.005"),
    PhysicsRange("scene.joint_damping", 0.025, 0.1, "log", "joint damping: x0.5 to x2 of the paper's 0.05"),
    PhysicsRange("scene.capsule_friction", 0.5, 1.1, "linear", "rope on rope: the paper's 0.8 +-0.3"),
    PhysicsRange("scene.floor_friction", 0.6, 1.4, "linear", "rope on table: the paper's 1.0 +-0.4"),
    PhysicsRange("scene.density_kg_m3", 700.0, 1400.0, "log", "mass: 0.9 to 1.8 g per segment (paper: unstated)"),
    PhysicsRange("scene.radius_m", 0.0045, 0.0055, "linear", "capsule radius: the paper's 5 mm +-10%"),
    PhysicsRange("scene.grasp_timeconst_s", 0.01, 0.03, "log", "how stiffly the gripper holds its segment"),
    PhysicsRange("scene.timestep_s", 0.004, 0.005, "linear", "integration step (larger ones go unstable)"),
    PhysicsRange("scene.iterations", 5, 30, "integer", "solver iterations: the paper's scene uses 10"),
    PhysicsRange("scene.tolerance", 1e-6, 1e-4, "log", "solver tolerance: the scene's 1e-5, x0.1 to x10"),
    PhysicsRange("motion.lift_height_m", 0.03, 0.07, "linear", "how high the held segment is lifted"),
    PhysicsRange("motion.speed_m_s", 0.3, 0.5, "linear", "gripper speed along an action"),
    PhysicsRange("motion.settle_speed_m_s", 0.005, 0.02, "log", "when a moving rope counts as settled"),
)


def draw_physics(seed: int, index: int, attempt: int, ranges: Iterable[PhysicsRange] = RANGES) -> dict[str, float]:
    """The physics of attempt ``attempt`` of trajectory ``index``: ``{"scene.joint_stiffness": ...}``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, index, attempt, PHYSICS_STREAM]))
    return {r.name: r.draw(rng) for r in ranges}


def ranges_record(ranges: Iterable[PhysicsRange] = RANGES) -> list[dict]:
    """The ranges as the manifest's spec records them."""
    return [{"name": r.name, "low": r.low, "high": r.high, "scale": r.scale} for r in ranges]


def _field_type(name: str) -> type:
    """The type of physics field ``name`` (``scene.floor_friction``: float); ``ValueError`` naming
    the known fields when there is none."""
    part, _, field = name.partition(".")
    configs = {"scene": RopeSceneConfig(), "motion": MotionConfig()}
    if part in configs and field in {f.name for f in dataclasses.fields(configs[part])}:
        return type(getattr(configs[part], field))
    known = ", ".join(f"{p}.{f.name}" for p, config in configs.items() for f in dataclasses.fields(config))
    raise ValueError(f"unknown physics field {name!r}; one of: {known}")


def apply_physics(
    scene: RopeSceneConfig, motion: MotionConfig, values: Mapping[str, object]
) -> tuple[RopeSceneConfig, MotionConfig]:
    """``scene`` and ``motion`` with the fields of ``values`` (``"scene.floor_friction": 0.4``)
    replaced; ``ValueError`` naming an unknown or mistyped field (the configs check ranges)."""
    changes: dict[str, dict[str, object]] = {"scene": {}, "motion": {}}
    for name, value in values.items():
        kind = _field_type(name)
        if kind is float and type(value) is int:
            value = float(value)
        if type(value) is not kind:
            raise ValueError(f"{name} must be {kind.__name__}, got {value!r}")
        part, _, field = name.partition(".")
        changes[part][field] = value
    return dataclasses.replace(scene, **changes["scene"]), dataclasses.replace(motion, **changes["motion"])


def parse_override(text: str) -> tuple[str, object]:
    """``"scene.floor_friction=0.4"`` -> ``("scene.floor_friction", 0.4)``, typed as the field."""
    name, sep, raw = text.partition("=")
    if not sep:
        raise ValueError(f"expected PART.FIELD=VALUE (e.g. scene.floor_friction=0.4), got {text!r}")
    kind = _field_type(name)
    if kind is bool:
        if raw.lower() not in ("true", "false"):
            raise ValueError(f"{name} must be true or false, got {raw!r}")
        return name, raw.lower() == "true"
    try:
        return name, kind(raw)
    except ValueError:
        raise ValueError(f"{name} must be {kind.__name__}, got {raw!r}") from None


def ranges_table(ranges: Iterable[PhysicsRange] = RANGES) -> str:
    """The ranges as the Markdown table of docs/randomization.md (a test keeps the two equal)."""
    lines = ["| field | paper's scene | low | high | drawn | why |", "|---|---|---|---|---|---|"]
    paper = {"scene": RopeSceneConfig(), "motion": MotionConfig()}
    for r in ranges:
        part, _, field = r.name.partition(".")
        default = getattr(paper[part], field)
        lines.append(f"| `{r.name}` | {default:g} | {r.low:g} | {r.high:g} | {r.scale} | {r.why} |")
    return "\n".join(lines) + "\n"
