"""What determines a generated dataset (:class:`GenerationSpec`) and the simulation of one shard
of it, in whichever process runs it: the local backend's pool (:mod:`~ropedreamer_core.data.generate`)
or a Ray worker (:mod:`~ropedreamer_core.data.ray_backend`).

Trajectory k is simulated from the seed sequence ``(seed, k, attempt)``: its arrays depend only on
the spec and k, never on the process or on which shard finished first. A trajectory whose physics
fails (:class:`SimulationUnstable`) is discarded, with its reason, and simulated again with the next
attempt number.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from ropedreamer_core.settings import REQUIRED, check_settings, setting
from ropedreamer_core.sim.protocol import ACTION_STEP_M, Trajectory, run_trajectory, sample_trajectory_plan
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
        return {**dataclasses.asdict(self), "scene": self.scene.to_dict()}


def simulate_trajectory(sim: RopeSimulator, spec: GenerationSpec, index: int) -> tuple[Trajectory, list[dict]]:
    """Trajectory ``index`` of ``spec``, retrying unstable attempts; returns it and the discards."""
    discarded = []
    for attempt in range(spec.max_attempts):
        rng = np.random.default_rng(np.random.SeedSequence([spec.seed, index, attempt]))
        plan = sample_trajectory_plan(rng, spec.scene.n_segments, spec.n_actions, spec.step_m)
        try:
            return run_trajectory(sim, plan), discarded
        except SimulationUnstable as error:
            log.warning("trajectory %d attempt %d discarded: %s", index, attempt, error)
            discarded.append({"trajectory": index, "attempt": attempt, "reason": str(error)})
    raise RuntimeError(f"trajectory {index}: all {spec.max_attempts} attempts were unstable")


_WORKER_SIM: dict[tuple, RopeSimulator] = {}


@dataclasses.dataclass(frozen=True)
class ShardArrays:
    """One simulated shard, as the driver writes it (see :func:`manifest.write_shard`)."""

    shard: int
    indices: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    discarded: list[dict]


def simulate_shard(spec: GenerationSpec, shard: int) -> ShardArrays:
    """Simulate shard ``shard`` of ``spec`` (in any process: local pool or Ray worker); the
    simulator is built once per process and reused."""
    key = (spec.scene, spec.motion)
    if key not in _WORKER_SIM:
        _WORKER_SIM.clear()
        _WORKER_SIM[key] = RopeSimulator(spec.scene, spec.motion)
    sim = _WORKER_SIM[key]
    indices = spec.shard_range(shard)
    states, actions, discarded = [], [], []
    for index in indices:
        trajectory, dropped = simulate_trajectory(sim, spec, index)
        states.append(trajectory.states)
        actions.append(trajectory.actions)
        discarded.extend(dropped)
    return ShardArrays(shard, np.asarray(indices, dtype=np.int64), np.stack(states), np.stack(actions), discarded)
