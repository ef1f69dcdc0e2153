"""``ropedreamer demo`` / ``make demo``: the pipeline on small embedded defaults.

Stage 1 (simulation): generate a few trajectories, print their crossing statistics and draw
rope states. Later stages (training, evaluation, ROS) are added by their issues.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.data.generate import GenerationSpec, generate_dataset
from ropedreamer_core.data.stats import crossing_statistics
from ropedreamer_core.plots import plot_rope_states
from ropedreamer_core.progress import progress_bar
from ropedreamer_core.topology import count_crossings, gauss_code


def run_demo(out: Path, trajectories: int = 4, workers: int = 2, seed: int = 0) -> dict:
    """Run the demo into ``out``; returns the summary it prints and writes to ``summary.json``."""
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    print(f"[1/2] simulating {trajectories} trajectories x 100 actions with {workers} workers ...", flush=True)
    spec = GenerationSpec(n_trajectories=trajectories, seed=seed, shard_size=1)
    generate_dataset(spec, out / "data", workers=workers, progress=progress_bar("simulate", "traj"))
    dataset = load_dataset(out / "data")
    sim_s = time.perf_counter() - start

    print("[2/2] crossing statistics and figures ...", flush=True)
    stats = crossing_statistics(dataset.states)
    counts = count_crossings(dataset.states[0])
    steps = [0, int(np.argmax(counts)), dataset.states.shape[1] - 1]
    figure = out / "rope_states.png"
    plot_rope_states(
        [dataset.states[0, t] for t in steps], [f"trajectory 0, step {t}" for t in steps], figure
    )
    summary = {
        "trajectories": trajectories,
        "simulation_wall_s": round(sim_s, 1),
        "wall_s_per_action_per_worker": round(sim_s * min(workers, trajectories) / dataset.actions[:, :, 0].size, 3),
        "share_of_states_with_crossing_after_step_20": round(stats["share_with_crossing"], 3),
        "crossing_histogram": stats["count_histogram"],
        "gauss_code_at_most_crossed_state": list(gauss_code(dataset.states[0, steps[1]])),
        "figure": str(figure),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return summary
