"""One CEM round (256 plans x 10 actions, the planner's default) with each model family's fast path.

``.venv/bin/python tools/bench_planning_round.py``: freshly initialised S models (latency does not
depend on the weights), the same window and goal, one warm-up plan each, then the wall time of
one more plan with ``iterations=1``, side by side in one process.
"""

from __future__ import annotations

import time

import torch

from ropedreamer_core.models.bench import _fresh_forecaster, _inputs
from ropedreamer_core.planning.cem import CEMPlanner, PlannerConfig

MODELS = ("rssm-res-s", "rssm-s", "ganet-s", "inbilstm-s")


def main() -> None:
    points, still, _ = _inputs(70, 0.01, 1, 10)
    window, actions = points[0].numpy(), still[0].numpy()
    goal = window[-1] + 0.05
    times = {}
    for name in MODELS:
        planner = CEMPlanner(_fresh_forecaster(name, "fast"), PlannerConfig(samples=256, horizon=10, iterations=1))
        planner.plan(window, actions, goal, held=35)  # warm-up (the compiled step, caches)
        begin = time.perf_counter()
        planner.plan(window, actions, goal, held=35)
        times[name] = time.perf_counter() - begin
    base = times[MODELS[0]]
    for name, seconds in times.items():
        print(f"{name}: one CEM round of 256 x 10 in {1e3 * seconds:.0f} ms ({seconds / base:.1f}x {MODELS[0]})")


if __name__ == "__main__":
    torch.set_num_threads(2)
    main()
