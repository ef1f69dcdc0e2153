"""Speed and fidelity benchmark of the simulator (``ropedreamer bench-sim``).

Speed: wall time, physics steps and ms per step of each action of one trajectory.
Fidelity: from the state before each benchmarked action, the same action is simulated again with
the converged reference numerics (:meth:`RopeSceneConfig.converged_reference`); the deviation is
the mean over segments of the distance between the two resulting states [m].
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ropedreamer_core.sim.protocol import sample_trajectory_plan
from ropedreamer_core.sim.scene import RopeSceneConfig
from ropedreamer_core.sim.simulator import MotionConfig, RopeSimulator


@dataclasses.dataclass(frozen=True)
class SimBenchmark:
    """Per-action figures of one benchmark run (arrays of length ``n_actions``)."""

    wall_s: np.ndarray
    steps: np.ndarray
    deviation_m: np.ndarray

    def summary(self) -> dict[str, float]:
        return {
            "actions": int(self.wall_s.size),
            "wall_s_per_action_median": float(np.median(self.wall_s)),
            "wall_s_per_action_mean": float(np.mean(self.wall_s)),
            "steps_per_action_median": float(np.median(self.steps)),
            "ms_per_step": float(1e3 * self.wall_s.sum() / self.steps.sum()),
            "deviation_mm_mean": float(1e3 * np.mean(self.deviation_m)) if self.deviation_m.size else float("nan"),
            "deviation_mm_max": float(1e3 * np.max(self.deviation_m)) if self.deviation_m.size else float("nan"),
        }


def benchmark_simulator(
    n_actions: int = 20,
    seed: int = 0,
    scene: RopeSceneConfig | None = None,
    motion: MotionConfig | None = None,
    reference_every: int = 1,
    progress: bool = False,
) -> SimBenchmark:
    """Run ``n_actions`` random actions; compare every ``reference_every``-th against the reference
    (0 skips the reference)."""
    scene = scene or RopeSceneConfig()
    motion = motion or MotionConfig()
    fast = RopeSimulator(scene, motion)
    reference = RopeSimulator(scene.converged_reference(), motion) if reference_every else None
    plan = sample_trajectory_plan(np.random.default_rng(seed), scene.n_segments, n_actions)
    fast.grasp(plan.grasp_segment)
    wall, steps, deviation = [], [], []
    iterator = range(n_actions)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="bench-sim", unit="action")
    for t in iterator:
        segment, dx, dy = plan.actions[t]
        before = fast.physics_state()
        steps_before = fast.steps.total
        start = time.perf_counter()
        fast.apply_action(int(segment), float(dx), float(dy))
        wall.append(time.perf_counter() - start)
        steps.append(fast.steps.total - steps_before)
        if reference is not None and t % reference_every == 0:
            reference.set_physics_state(before)
            reference.apply_action(int(segment), float(dx), float(dy))
            deviation.append(float(np.mean(np.linalg.norm(reference.points() - fast.points(), axis=1))))
    return SimBenchmark(np.array(wall), np.array(steps), np.array(deviation))


def machine_description() -> str:
    """CPU model and core count, for benchmark tables."""
    import os
    import platform

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            model = next(line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{model}, {os.cpu_count()} cores"
