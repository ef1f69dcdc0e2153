"""The physics reference: each rollout re-simulated from its last observed state with the project's
own simulator (the scene and motion settings the dataset was generated with).

It shows how much of a forecast's error is the scene's own unpredictability (a settled rope is
sensitive to friction: small differences grow over 50 actions) and what the physics costs per
forecast. The simulator starts from the recorded points at rest (:meth:`RopeSimulator.set_rope`):
velocities and capsule twist are not in a recorded state.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import time
from collections.abc import Callable

import numpy as np

from ropedreamer_core.sim import MotionConfig, RopeSceneConfig, RopeSimulator, SimulationUnstable


def scene_of(manifest: dict) -> tuple[RopeSceneConfig, MotionConfig] | None:
    """The scene and motion a generated dataset was simulated with (None for bag-derived data)."""
    spec = manifest.get("spec", {})
    if "scene" not in spec or "motion" not in spec:
        return None
    return RopeSceneConfig(**spec["scene"]), MotionConfig(**spec["motion"])


def _resimulate(task: tuple) -> tuple[np.ndarray, float]:
    scene, motion, start, plan = task
    sim = RopeSimulator(scene, motion)
    began = time.perf_counter()
    try:
        sim.set_rope(start, int(plan[0, 0]))
        states = []
        for segment, dx, dy in plan:
            sim.apply_action(int(segment), float(dx), float(dy))
            states.append(sim.points())
        return np.asarray(states), time.perf_counter() - began
    except SimulationUnstable:
        return np.full((len(plan), *start.shape), np.nan), time.perf_counter() - began


def physics_forecasts(
    scene: RopeSceneConfig,
    motion: MotionConfig,
    starts: np.ndarray,
    plans: np.ndarray,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, float, int]:
    """Re-simulate ``plans (R, H, 3)`` from ``starts (R, L, 3)`` [m]: the states ``(R, H, L, 3)``
    (NaN for a rollout whose physics went unstable), the median seconds per rollout, and how
    many went unstable. ``progress(done, R)`` is called after every rollout."""
    tasks = [(scene, motion, s, p) for s, p in zip(starts, plans)]
    results = []
    with contextlib.ExitStack() as stack:
        if workers > 1:
            pool = stack.enter_context(multiprocessing.get_context("spawn").Pool(workers))
            done = pool.imap(_resimulate, tasks)  # in order, one rollout per task
        else:
            done = map(_resimulate, tasks)
        for result in done:
            results.append(result)
            if progress:
                progress(len(results), len(tasks))
    states = np.stack([r[0] for r in results])
    unstable = int(np.isnan(states).any(axis=(1, 2, 3)).sum())
    return states, float(np.median([r[1] for r in results])), unstable
