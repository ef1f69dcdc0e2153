"""``ropedreamer demo`` / ``make demo-offline``: the offline pipeline on small embedded defaults
(``make demo`` runs the ROS node set instead: ``ropedreamer_ros/demo.py``).

1. simulate a few trajectories with the dataset generator;
2. crossing statistics and a picture of rope states;
3. train the tiny RopeDreamer RSSM on them for a few epochs;
4. the paper's open-loop protocol (5 warm-up steps, 50 forecast steps) on the test split: RMSE
   per step and forecast vs truth overlays.
Everything lands in ``out``; ``summary.json`` holds the figures printed at the end.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.data.generate import GenerationSpec, generate_dataset
from ropedreamer_core.data.stats import crossing_statistics
from ropedreamer_core.evaluation.metrics import rmse_mm
from ropedreamer_core.evaluation.open_loop import HORIZON, WARMUP, open_loop_forecasts, rollout_starts
from ropedreamer_core.models.checkpoint import load_checkpoint
from ropedreamer_core.plots import plot_forecast_overlay, plot_rmse_per_step, plot_rope_states
from ropedreamer_core.progress import progress_bar
from ropedreamer_core.topology import count_crossings, gauss_code
from ropedreamer_core.training.trainer import BEST, TrainConfig, train

DEMO_TRAINING = TrainConfig(model="rssm-tiny", epochs=40, batch_size=8, lr=1e-3, window=24, patience=40)
"""A few minutes of CPU: enough to see the pipeline work, not a trained model."""


def run_demo(out: Path, trajectories: int = 10, workers: int = 2, seed: int = 0) -> dict:
    """Run the demo into ``out``; returns the summary it prints and writes to ``summary.json``."""
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    print(f"[1/4] simulating {trajectories} trajectories x 100 actions with {workers} workers ...", flush=True)
    spec = GenerationSpec(n_trajectories=trajectories, seed=seed, shard_size=1)
    generate_dataset(spec, out / "data", workers=workers, progress=progress_bar("simulate", "traj"))
    dataset = load_dataset(out / "data")
    sim_s = time.perf_counter() - start

    print("[2/4] crossing statistics and rope states ...", flush=True)
    stats = crossing_statistics(dataset.states)
    counts = count_crossings(dataset.states[0])
    steps = [0, int(np.argmax(counts)), dataset.states.shape[1] - 1]
    plot_rope_states(
        [dataset.states[0, t] for t in steps], [f"trajectory 0, step {t}" for t in steps], out / "rope_states.png"
    )

    print(f"[3/4] training {DEMO_TRAINING.model} for {DEMO_TRAINING.epochs} epochs ...", flush=True)
    train_start = time.perf_counter()
    bar = progress_bar("train", "batch")
    record = train(out / "data", out / "run", DEMO_TRAINING, progress=bar)
    bar.close()
    train_s = time.perf_counter() - train_start

    print(f"[4/4] open-loop forecasts ({WARMUP} warm-up, {HORIZON} forecast steps) on the test split ...", flush=True)
    forecaster = load_checkpoint(out / "run" / BEST).forecaster()
    states, actions = dataset.subset("test")
    starts = rollout_starts(len(states), states.shape[1], WARMUP, HORIZON, stride=10)
    predicted, truth = open_loop_forecasts(forecaster, states, actions, starts)
    rmse = rmse_mm(predicted, truth)
    plot_rmse_per_step(
        {"RopeDreamer tiny (demo training)": rmse}, out / "rmse_per_step.png", title="open-loop RMSE, test split"
    )
    plot_forecast_overlay(truth[0], {"RopeDreamer tiny": predicted[0]}, [1, 10, 20, 50], out / "forecast_overlay.png")
    summary = {
        "trajectories": trajectories,
        "simulation_wall_s": round(sim_s, 1),
        "wall_s_per_action_per_worker": round(sim_s * min(workers, trajectories) / dataset.actions[:, :, 0].size, 3),
        "share_of_states_with_crossing_after_step_20": round(stats["share_with_crossing"], 3),
        "crossing_histogram": stats["count_histogram"],
        "gauss_code_at_most_crossed_state": list(gauss_code(dataset.states[0, steps[1]])),
        "training_wall_s": round(train_s, 1),
        "best_validation_loss": round(record["best_val"], 3),
        "test_rollouts": int(len(starts)),
        "rmse_mm_at_step": {str(s): round(float(rmse[:, s - 1].mean()), 1) for s in (1, 10, 50)},
        "figures": [
            str(out / name)
            for name in ("rope_states.png", "run/loss_curves.png", "rmse_per_step.png", "forecast_overlay.png")
        ],
        "total_wall_s": round(time.perf_counter() - start, 1),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return summary
