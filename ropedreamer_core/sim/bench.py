"""Speed, profile and fidelity benchmark of the simulator (``ropedreamer bench-sim``).

Every variant runs the same random actions, each from its own previous state (the states it
would record in a dataset), side by side in one run, so their ratios share the machine's
conditions. Per action: wall time, physics steps (motion / settle) and the deviation from the
converged reference, i.e. the same action from the same state simulated with the tight numerics
of :meth:`RopeSceneConfig.converged_reference` of the first variant's scene and settled to
:data:`REFERENCE_SETTLE_M_S`; the deviation is the mean over segments of the distance between the
two resulting states [m]. A variant with the reference's joints hands it its whole physics state;
one with other joints (a universal rope against the paper's ball joints) its pose at rest
(:meth:`RopeSimulator.match_pose`: the settled start moves slower than 0.01 m/s; for the default
this changes the deviation by 0.01-0.02 mm).
The profile splits each variant's wall time by MuJoCo's own timers (collision and kinematics,
constraint solver, integration) plus the Python around the steps.
"""

from __future__ import annotations

import dataclasses
import time

import mujoco
import numpy as np

from ropedreamer_core.sim.protocol import sample_trajectory_plan
from ropedreamer_core.sim.scene import RopeSceneConfig
from ropedreamer_core.sim.simulator import MotionConfig, RopeSimulator

REFERENCE_SETTLE_M_S = 0.01
"""Settle speed of the reference [m/s] (the default simulator's criterion)."""
VARIANTS: dict[str, tuple[RopeSceneConfig, MotionConfig]] = {
    "default": (RopeSceneConfig(), MotionConfig()),
    "settle-0.05": (RopeSceneConfig(), MotionConfig(settle_speed_m_s=0.05)),
    "cg-8": (RopeSceneConfig(iterations=8), MotionConfig()),
    "dt-7.5ms": (RopeSceneConfig(timestep_s=0.0075, grasp_timeconst_s=0.015), MotionConfig()),
    "newton-5": (RopeSceneConfig(solver="Newton", iterations=5), MotionConfig()),
    "universal": (RopeSceneConfig(joints="universal"), MotionConfig()),
}
"""``default``: the simulator that generates the datasets; the others change one thing each
(``bench-sim --compare`` runs them all on the same actions): ``settle-0.05`` takes the rope as
settled at 0.05 m/s instead of 0.01 m/s (its ropes are still creeping: a rope put down is still
up to 14 mm above the table); ``cg-8``: 8 solver iterations instead of 10; ``dt-7.5ms``: a 7.5 ms
step (the grasp weld's time constant must then be 15 ms); ``newton-5``: the Newton solver;
``universal``: universal joints (no twist, not the paper's scene), against the ball rope's
reference."""
_PROFILE_TIMERS = {
    "position": mujoco.mjtTimer.mjTIMER_POSITION,
    "velocity": mujoco.mjtTimer.mjTIMER_VELOCITY,
    "actuation": mujoco.mjtTimer.mjTIMER_ACTUATION,
    "constraint": mujoco.mjtTimer.mjTIMER_CONSTRAINT,
    "advance": mujoco.mjtTimer.mjTIMER_ADVANCE,
}
"""MuJoCo timers of the step's phases (position: kinematics, inertia factorisation, collision;
constraint: the solver; advance: the implicit integration with its factorisation)."""


@dataclasses.dataclass(frozen=True)
class SimBenchmark:
    """Per-action figures of one variant (arrays of length ``n_actions``) and its profile."""

    wall_s: np.ndarray
    motion_steps: np.ndarray
    settle_steps: np.ndarray
    deviation_m: np.ndarray
    profile_s: dict[str, float]
    """Seconds in each phase of :data:`_PROFILE_TIMERS` over the run, and ``python`` (the rest)."""

    @property
    def steps(self) -> np.ndarray:
        return self.motion_steps + self.settle_steps

    def summary(self) -> dict[str, float]:
        total = float(self.wall_s.sum())
        return {
            "actions": int(self.wall_s.size),
            "wall_s_per_action_median": float(np.median(self.wall_s)),
            "wall_s_per_action_mean": float(np.mean(self.wall_s)),
            "steps_per_action_median": float(np.median(self.steps)),
            "motion_steps_per_action_median": float(np.median(self.motion_steps)),
            "settle_steps_per_action_median": float(np.median(self.settle_steps)),
            "ms_per_step": float(1e3 * total / self.steps.sum()),
            "deviation_mm_mean": float(1e3 * np.mean(self.deviation_m)) if self.deviation_m.size else float("nan"),
            "deviation_mm_max": float(1e3 * np.max(self.deviation_m)) if self.deviation_m.size else float("nan"),
            **{f"share_{phase}": seconds / total for phase, seconds in self.profile_s.items()},
        }


def benchmark_simulator(
    n_actions: int = 20,
    seed: int = 0,
    variants: dict[str, tuple[RopeSceneConfig, MotionConfig]] | None = None,
    reference: bool = True,
    progress: bool = False,
) -> dict[str, SimBenchmark]:
    """Run ``n_actions`` random actions on each of ``variants`` (default :data:`VARIANTS`, all of
    one rope); compares each against the converged reference unless ``reference`` is False."""
    variants = variants or VARIANTS
    sims = {name: RopeSimulator(scene, motion) for name, (scene, motion) in variants.items()}
    scene = next(iter(sims.values())).scene
    converged = None
    if reference:
        converged = RopeSimulator(scene.converged_reference(), MotionConfig(settle_speed_m_s=REFERENCE_SETTLE_M_S))
    plan = sample_trajectory_plan(np.random.default_rng(seed), scene.n_segments, n_actions)
    for sim in sims.values():
        sim.grasp(plan.grasp_segment)
    figures = {name: {"wall": [], "motion": [], "settle": [], "deviation": []} for name in sims}
    phases = {name: np.zeros(len(_PROFILE_TIMERS)) for name in sims}
    iterator = range(n_actions)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="bench-sim", unit="action")
    for t in iterator:
        segment, dx, dy = int(plan.actions[t][0]), float(plan.actions[t][1]), float(plan.actions[t][2])
        for name, sim in sims.items():
            target = None
            if converged is not None:  # the reference's action from this variant's state
                if sim.scene.joints == converged.scene.joints:
                    converged.set_physics_state(sim.physics_state())
                else:
                    converged.match_pose(sim)
                converged.apply_action(segment, dx, dy)
                target = converged.points()
            motion, settle, timers = sim.steps.motion, sim.steps.settle, _phase_seconds(sim)
            began = time.perf_counter()
            sim.apply_action(segment, dx, dy)
            figures[name]["wall"].append(time.perf_counter() - began)
            phases[name] += _phase_seconds(sim) - timers
            figures[name]["motion"].append(sim.steps.motion - motion)
            figures[name]["settle"].append(sim.steps.settle - settle)
            if target is not None:
                gap = np.linalg.norm(target - sim.points(), axis=1)
                figures[name]["deviation"].append(float(np.mean(gap)))
    results = {}
    for name, sim in sims.items():
        wall = np.array(figures[name]["wall"])
        profile = dict(zip(_PROFILE_TIMERS, phases[name].tolist()))
        profile["python"] = max(0.0, float(wall.sum()) - sum(profile.values()))
        results[name] = SimBenchmark(
            wall,
            np.array(figures[name]["motion"]),
            np.array(figures[name]["settle"]),
            np.array(figures[name]["deviation"]),
            profile,
        )
    return results


def _phase_seconds(sim: RopeSimulator) -> np.ndarray:
    """MuJoCo's accumulated seconds in each phase of :data:`_PROFILE_TIMERS` so far."""
    return np.array([sim.data.timer[timer].duration for timer in _PROFILE_TIMERS.values()])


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
