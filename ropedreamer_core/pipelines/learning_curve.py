"""``ropedreamer learning-curve``: one model trained on growing shares of one training split.

For each size N the model is trained on the first N trajectories of the dataset's training split
(``OUT/runs/n<N>``, resumable, the same recipe and budget for every N), every best-validation
checkpoint is evaluated on the same test rollouts (``OUT/report``), and a power law
``RMSE(N) = a * N^b`` is fitted per forecast step in log-log space and extrapolated (by default to
the paper's 8,000 training trajectories). Writes ``curve.json``, ``curve.md`` and
``learning_curve.png``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ropedreamer_core.evaluation.report import evaluate
from ropedreamer_core.progress import progress_bar
from ropedreamer_core.training.trainer import BEST, PRESETS, TrainConfig, train

CURVE_STEPS = (1, 10, 50)
"""Forecast steps the curve follows (beside the posterior reconstruction)."""


def fit_power_law(sizes: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """``(a, b)`` of the least-squares line ``log v = log a + b log N``."""
    b, log_a = np.polyfit(np.log(sizes), np.log(values), 1)
    return float(np.exp(log_a)), float(b)


def run_learning_curve(
    data_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    sizes: tuple[int, ...],
    model: str = "rssm-res-s",
    preset: str = "fit",
    minutes: float = 0.0,
    epochs: int = 200,
    rollouts: int = 500,
    extrapolate_to: int = 8000,
    settings: dict | None = None,
) -> dict:
    """Train, evaluate and fit; returns the ``curve.json`` record. ``settings`` override further
    :class:`TrainConfig` fields of the recipe (window, batch size, ...)."""
    if len(sizes) < 2 or sorted(set(sizes)) != list(sizes):
        raise ValueError(f"sizes must be at least two increasing trajectory counts, got {list(sizes)}")
    out = Path(out_dir)
    checkpoints = []
    for n in sizes:
        recipe = {**PRESETS[preset], **(settings or {})}
        config = TrainConfig(**recipe, model=model, train_trajectories=n, epochs=epochs, max_minutes=minutes)
        bar = progress_bar(f"train on {n}", "batch")
        train(data_dir, out / "runs" / f"n{n}", config, progress=bar)
        bar.close()
        checkpoints.append(str(out / "runs" / f"n{n}" / BEST))
    report = evaluate(
        data_dir, checkpoints, out / "report", max_rollouts=rollouts, progress=progress_bar("evaluate", "model")
    )
    rows = list(report["models"].values())
    curves = {f"rmse t={s} [mm]": [r["rmse_mm_mean"][s - 1] for r in rows] for s in CURVE_STEPS}
    if all("recon_mm_mean" in r for r in rows):
        curves["posterior recon t=0 [mm]"] = [r["recon_mm_mean"] for r in rows]
    n = np.asarray(sizes, dtype=float)
    fits = {}
    for name, values in curves.items():
        a, b = fit_power_law(n, np.asarray(values))
        fits[name] = {"a": a, "b": b, f"at_{extrapolate_to}": a * extrapolate_to**b}
    record = {
        "data": str(data_dir),
        "model": model,
        "preset": preset,
        "minutes_per_size": minutes,
        "sizes": list(sizes),
        "rollouts": report["rollouts"],
        "curves": curves,
        "fits": fits,
        "extrapolate_to": extrapolate_to,
    }
    from ropedreamer_core.plots import plot_learning_curve

    plot_learning_curve(
        n,
        curves,
        fits,
        extrapolate_to,
        out / "learning_curve.png",
        title=f"{model} on {data_dir} ({report['rollouts']} test rollouts)",
    )
    (out / "curve.json").write_text(json.dumps(record, indent=1) + "\n")
    (out / "curve.md").write_text(curve_table(record))
    return record


def curve_table(record: dict) -> str:
    """The curve as a Markdown table, with the fitted exponent and the extrapolation."""
    target = record["extrapolate_to"]
    head = " | ".join(f"N={n}" for n in record["sizes"])
    lines = [f"| | {head} | fit a·N^b: b | at N={target} |", "|---|" + "---|" * (len(record["sizes"]) + 2)]
    for name, values in record["curves"].items():
        fit = record["fits"][name]
        cells = " | ".join(f"{v:.1f}" for v in values)
        lines.append(f"| {name} | {cells} | {fit['b']:.2f} | {fit[f'at_{target}']:.1f} |")
    return "\n".join(lines) + "\n"
