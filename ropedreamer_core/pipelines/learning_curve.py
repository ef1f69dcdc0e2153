"""``ropedreamer learning-curve``: one model trained on growing shares of one training split.

For each size N the model is trained on the first N trajectories of the dataset's training split
(``OUT/runs/n<N>``, resumable, the same recipe and budget for every N), every best-validation
checkpoint is evaluated on the same test rollouts (``OUT/report``), and a power law
``RMSE(N) = a * N^b`` is fitted per forecast step in log-log space and extrapolated (by default to
the paper's 8,000 training trajectories). Writes ``curve.json``, ``curve.md`` and
``learning_curve.png``. A finished run of the same recipe on the same data may stand for a size
(``reuse``, e.g. the shipped checkpoint for the whole training split) instead of training it again.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from ropedreamer_core.data.manifest import manifest_hash, read_manifest
from ropedreamer_core.evaluation.report import evaluate
from ropedreamer_core.models.checkpoint import load_checkpoint
from ropedreamer_core.progress import progress_bar
from ropedreamer_core.training.trainer import BEST, PRESETS, TrainConfig, saved_train_config, train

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
    reuse: dict[int, str] | None = None,
) -> dict:
    """Train, evaluate and fit; returns the ``curve.json`` record. ``settings`` override further
    :class:`TrainConfig` fields of the recipe (window, batch size, ...); ``reuse`` maps sizes to
    checkpoints that stand for them (checked by :func:`check_reused`)."""
    if len(sizes) < 2 or sorted(set(sizes)) != list(sizes):
        raise ValueError(f"sizes must be at least two increasing trajectory counts, got {list(sizes)}")
    reuse = reuse or {}
    if set(reuse) - set(sizes):
        raise ValueError(f"reused sizes {sorted(set(reuse) - set(sizes))} are not among the sizes {list(sizes)}")
    out = Path(out_dir)
    recipe = {**PRESETS[preset], **(settings or {})}
    settled = dict(model=model, epochs=epochs, max_minutes=minutes)
    configs = {n: TrainConfig(**recipe, **settled, train_trajectories=n) for n in sizes}
    for n, path in reuse.items():  # before any training
        check_reused(path, data_dir, configs[n])
    checkpoints = []
    for n, config in configs.items():
        if n in reuse:
            checkpoints.append(str(reuse[n]))
            continue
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
        "reused": {str(n): str(path) for n, path in reuse.items()},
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


def check_reused(path: str | os.PathLike, data_dir: str | os.PathLike, config: TrainConfig) -> None:
    """Refuse a checkpoint that is not a run of ``config`` on ``data_dir``: another model, other
    data (manifest hash), another number of training trajectories, or another recipe."""
    checkpoint = load_checkpoint(path)
    manifest = read_manifest(data_dir)  # the hash and the split, without loading the shards
    if checkpoint.data.get("manifest_hash") != manifest_hash(manifest):
        raise ValueError(f"{path} was trained on other data than {data_dir} (manifest hash differs)")
    trained = saved_train_config(checkpoint.training["config"])
    n_train = len(manifest["split"]["train"])
    if trained.get("train_trajectories", 0) in (0, n_train) and config.train_trajectories == n_train:
        trained["train_trajectories"] = n_train  # 0: the whole training split
    wanted = dataclasses.asdict(config)
    differing = sorted(k for k in wanted if trained.get(k) != wanted[k])
    if differing:
        details = ", ".join(f"{k} {trained.get(k)!r} instead of {wanted[k]!r}" for k in differing)
        raise ValueError(f"{path} is not a run of this curve's recipe: {details}")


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
