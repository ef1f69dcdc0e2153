"""``ropedreamer benchmark``: one dataset, every model trained with the same budget, one report.

Steps: generate the dataset (a complete dataset already in the data directory is used as it is;
an unfinished one is completed), train
each model in ``OUT/runs/<model>`` with the same :class:`TrainConfig` except the model name
(re-running resumes), evaluate every best-validation checkpoint on the same test rollouts
(``OUT/report``: :mod:`ropedreamer_core.evaluation.report`), and write ``OUT/benchmark.json`` and
``OUT/benchmark.md`` (the report table plus what each model got of the budget).

The budget is the same for every model: the epoch cap, early stopping, and a wall-clock cap per
model (``minutes``, training + validation). On a CPU the wall-clock cap is what binds for the
large one-step baselines, which cost tens of times more compute per training window than the
RSSM; the budget table says how many epochs each model reached.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from ropedreamer_core.data.generate import GenerationSpec, generate_dataset
from ropedreamer_core.data.manifest import read_manifest
from ropedreamer_core.evaluation.report import evaluate
from ropedreamer_core.models.registry import MODEL_NAMES
from ropedreamer_core.progress import progress_bar
from ropedreamer_core.training.trainer import BEST, TrainConfig, train


@dataclasses.dataclass(frozen=True)
class BenchmarkConfig:
    """What one benchmark run trains and evaluates."""

    trajectories: int = 200
    epochs: int = 200
    minutes: float = 15.0
    """Wall-clock budget per model [min] (0: none, train to early stopping or ``epochs``)."""
    models: tuple[str, ...] = ("rssm-s", "rssm-det-s", "ganet-s", "inbilstm-s")
    seed: int = 0
    rollouts: int = 500

    def __post_init__(self) -> None:
        unknown = [m for m in self.models if m not in MODEL_NAMES]
        if unknown:
            raise ValueError(f"unknown models {', '.join(unknown)}; choose from {', '.join(MODEL_NAMES)}")
        if not self.models:
            raise ValueError("the benchmark needs at least one model")
        if self.trajectories < 3 or self.epochs <= 0 or self.minutes < 0:
            raise ValueError("trajectories must be >= 3, epochs positive and minutes >= 0")


SCALES = {
    "cpu": BenchmarkConfig(),
    "paper": BenchmarkConfig(
        trajectories=10_000,
        minutes=0.0,
        models=(
            "rssm-s",
            "rssm-m",
            "rssm-l",
            "rssm-det-s",
            "ganet-xs",
            "ganet-s",
            "ganet-m",
            "ganet-l1",
            "ganet-l2",
            "ganet-xl",
            "ganet-quat-xs",
            "inbilstm-s",
            "inbilstm-m",
            "inbilstm-l",
        ),
    ),  # fmt: skip
}
"""``cpu``: the default, under 2 hours on a 2-core CPU; ``paper``: the paper's settings (a GPU's work)."""


def run_benchmark(
    config: BenchmarkConfig, out_dir: str | os.PathLike, data_dir: str | os.PathLike | None = None, workers: int = 1
) -> dict:
    """Run (or resume) the benchmark in ``out_dir``; returns the summary written to benchmark.json."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = Path(data_dir) if data_dir else out / "data"
    n_trajectories = _prepare_dataset(config, data, workers)
    budget = {}
    for name in config.models:
        run = out / "runs" / name
        bar = progress_bar(f"train {name}", "batch")
        record = train(
            data,
            run,
            TrainConfig(model=name, epochs=config.epochs, max_minutes=config.minutes, seed=config.seed),
            progress=bar,
        )
        bar.close()
        best = min(record["history"], key=lambda row: row["val_loss"])
        budget[name] = {
            "epochs": record["epoch"],
            "best_epoch": best["epoch"],
            "finished": record["finished"],
            "minutes": round(sum(row["epoch_seconds"] for row in record["history"]) / 60, 2),
            "train_windows_per_s": round(best["windows_per_s"], 2),
        }
    report = evaluate(
        data,
        [str(out / "runs" / name / BEST) for name in config.models],
        out / "report",
        max_rollouts=config.rollouts,
        progress=progress_bar("evaluate", "model"),
    )
    summary = {
        "config": dataclasses.asdict(config),
        "data": str(data),
        "trajectories": n_trajectories,
        "budget": budget,
        "report": str(out / "report"),
    }
    (out / "benchmark.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "benchmark.md").write_text(
        budget_table(config, n_trajectories, budget) + "\n" + (out / "report" / "report.md").read_text()
    )
    return {**summary, "rollouts": report["rollouts"]}


def _prepare_dataset(config: BenchmarkConfig, data: Path, workers: int) -> int:
    """Generate (or complete) the dataset in ``data`` unless a complete one is there; returns its
    number of trajectories."""
    try:
        manifest = read_manifest(data)
    except FileNotFoundError:
        manifest = {}
    if not manifest.get("complete"):
        bar = progress_bar("generate", "trajectory")
        manifest = generate_dataset(
            GenerationSpec(config.trajectories, seed=config.seed), data, workers=workers, progress=bar
        )
        bar.close()
    return sum(len(indices) for indices in manifest["split"].values())


def budget_table(config: BenchmarkConfig, n_trajectories: int, budget: dict) -> str:
    """Markdown: what each model got of the shared budget."""
    cap = f"{config.minutes:g} min per model" if config.minutes else "no time cap"
    lines = [
        f"Budget: at most {config.epochs} epochs, early stopping after 10 epochs without validation gain, {cap}; "
        f"{n_trajectories} trajectories, training seed {config.seed}.",
        "",
        "| model | epochs run | best epoch | training min | train windows/s | stopped by |",
        "|---|---|---|---|---|---|",
    ]
    for name, b in budget.items():
        lines.append(
            f"| {name} | {b['epochs']} | {b['best_epoch']} | "
            f"{b['minutes']:.1f} | {b['train_windows_per_s']:.1f} | {b['finished']} |"
        )
    return "\n".join(lines) + "\n"
