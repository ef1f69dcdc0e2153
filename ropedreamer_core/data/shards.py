"""What determines a generated dataset (:class:`GenerationSpec`) and the simulation of one shard
of it, in whichever process runs it: the local backend's pool (:mod:`~ropedreamer_core.data.generate`)
or a Ray worker (:mod:`~ropedreamer_core.data.ray_backend`).

Trajectory k is simulated from the seed sequence ``(seed, k, attempt)``: its arrays depend only on
the spec and k, never on the process or on which shard finished first. A trajectory whose physics
fails (:class:`SimulationUnstable`) is discarded, with its reason, and simulated again with the next
attempt number. With ``randomize`` each attempt also draws its physics
(:mod:`~ropedreamer_core.sim.randomization`), and the kept draw is recorded with the trajectory.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from ropedreamer_core.settings import REQUIRED, check_settings, setting
from ropedreamer_core.sim.protocol import ACTION_STEP_M, Trajectory, run_trajectory, sample_trajectory_plan
from ropedreamer_core.sim.randomization import apply_physics, draw_physics, ranges_record
from ropedreamer_core.sim.scene import RopeSceneConfig
from ropedreamer_core.sim.simulator import MotionConfig, RopeSimulator, SimulationUnstable

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class GenerationSpec:
    """Everything that determines a generated dataset's arrays (the settings of ``ropedreamer
    generate``, the scene's ``segments`` and ``joints`` among them)."""

    n_trajectories: int = setting(REQUIRED, "number of trajectories N", low=1, flag="trajectories")
    n_actions: int = setting(100, "actions per trajectory T", low=1, flag="actions")
    seed: int = setting(0, "base seed")
    shard_size: int = setting(10, "trajectories per shard file", low=1)
    randomize: bool = setting(
        False,
        "draw each trajectory's physics (stiffness, damping, friction, mass, radius, solver, motion) "
        "from the ranges of docs/randomization.md; each draw is recorded in its shard and the manifest",
    )
    step_m: float = ACTION_STEP_M
    max_attempts: int = 10
    scene: RopeSceneConfig = dataclasses.field(default_factory=RopeSceneConfig)
    motion: MotionConfig = dataclasses.field(default_factory=MotionConfig)

    def __post_init__(self) -> None:
        check_settings(self)
        if self.max_attempts <= 0:
            raise ValueError(f"max_attempts must be positive, got {self.max_attempts}")

    @property
    def n_shards(self) -> int:
        return -(-self.n_trajectories // self.shard_size)

    def shard_range(self, shard: int) -> range:
        first = shard * self.shard_size
        return range(first, min(first + self.shard_size, self.n_trajectories))

    def to_dict(self) -> dict:
        """The spec as its manifest records it; ``randomize`` only when set (as its ranges), so
        the manifests of the paper's scene keep their hashes."""
        fields = {**dataclasses.asdict(self), "scene": self.scene.to_dict()}
        if self.randomize:
            fields["randomize"] = {"ranges": ranges_record()}
        else:
            del fields["randomize"]
        return fields


_WORKER_SIM: dict[tuple, RopeSimulator] = {}


def _simulator(scene: RopeSceneConfig, motion: MotionConfig) -> RopeSimulator:
    """This process's simulator of ``scene`` and ``motion``, built when they change."""
    key = (scene, motion)
    if key not in _WORKER_SIM:
        _WORKER_SIM.clear()
        _WORKER_SIM[key] = RopeSimulator(scene, motion)
    return _WORKER_SIM[key]


def simulate_trajectory(spec: GenerationSpec, index: int) -> tuple[Trajectory, list[dict], dict | None]:
    """Trajectory ``index`` of ``spec``, retrying unstable attempts; returns it, the discards and
    its physics draw (None without ``randomize``)."""
    discarded = []
    for attempt in range(spec.max_attempts):
        rng = np.random.default_rng(np.random.SeedSequence([spec.seed, index, attempt]))
        plan = sample_trajectory_plan(rng, spec.scene.n_segments, spec.n_actions, spec.step_m)
        physics = draw_physics(spec.seed, index, attempt) if spec.randomize else None
        scene, motion = apply_physics(spec.scene, spec.motion, physics or {})
        try:
            return run_trajectory(_simulator(scene, motion), plan), discarded, physics
        except SimulationUnstable as error:
            log.warning("trajectory %d attempt %d discarded: %s", index, attempt, error)
            discarded.append({"trajectory": index, "attempt": attempt, "reason": str(error)})
            if physics:
                discarded[-1]["physics"] = physics
    raise RuntimeError(f"trajectory {index}: all {spec.max_attempts} attempts were unstable")


@dataclasses.dataclass(frozen=True)
class ShardArrays:
    """One simulated shard, as the driver writes it (see :func:`manifest.write_shard`)."""

    shard: int
    indices: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    discarded: list[dict]
    physics: list[dict] | None = None
    """Each trajectory's physics draw, in ``indices`` order (randomised datasets only)."""


def simulate_shard(spec: GenerationSpec, shard: int) -> ShardArrays:
    """Simulate shard ``shard`` of ``spec`` (in any process: local pool or Ray worker); a process
    reuses its simulator while the physics stays the same."""
    indices = spec.shard_range(shard)
    states, actions, discarded, physics = [], [], [], []
    for index in indices:
        trajectory, dropped, drawn = simulate_trajectory(spec, index)
        states.append(trajectory.states)
        actions.append(trajectory.actions)
        discarded.extend(dropped)
        physics.append(drawn)
    return ShardArrays(
        shard,
        np.asarray(indices, dtype=np.int64),
        np.stack(states),
        np.stack(actions),
        discarded,
        physics if spec.randomize else None,
    )
