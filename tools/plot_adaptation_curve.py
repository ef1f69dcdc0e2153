"""The adaptation curve figure of docs/your-own-rope.md from finished adaptation runs.

``.venv/bin/python tools/plot_adaptation_curve.py OUT.png ZERO_SHOT_WORLD.json ZERO_SHOT_PAPER.json N=RUN ...``:
each RUN directory holds ``eval_world/report.json`` (the other world's held-out rollouts),
``eval_ds2000/report.json`` (the paper's scene) and ``metrics.csv``; the zero-shot reports are
``evaluate`` reports of the shipped checkpoint on the same rollouts. Plots RMSE at t = 10 and 50
against N, on both, with each run's training minutes written beside its point.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from ropedreamer_core.plots import _pyplot


def _rmse(report: Path, steps=(10, 50)) -> list[float]:
    model = next(iter(json.loads(report.read_text())["models"].values()))
    return [model["rmse_mm_mean"][s - 1] for s in steps]


def main() -> None:
    out, world0, paper0, *runs = sys.argv[1:]
    points = [(0, _rmse(Path(world0)), _rmse(Path(paper0)), 0.0)]
    for item in runs:
        n, run = item.split("=", 1)
        with open(Path(run) / "metrics.csv") as f:
            minutes = sum(float(r["epoch_seconds"]) for r in csv.DictReader(f)) / 60
        points.append(
            (int(n), _rmse(Path(run) / "eval_world/report.json"), _rmse(Path(run) / "eval_ds2000/report.json"), minutes)
        )
    points.sort()
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, k, step in ((axes[0], 0, 10), (axes[1], 1, 50)):
        ns = [p[0] for p in points]
        ax.plot(ns, [p[1][k] for p in points], "o-", label="other world (held-out)")
        ax.plot(ns, [p[2][k] for p in points], "s--", label="paper's scene (forgetting)")
        for n, world, _, minutes in points[1:]:
            ax.annotate(f"{minutes:.1f} min", (n, world[k]), textcoords="offset points", xytext=(4, 6), fontsize=8)
        ax.set_xlabel("recorded trajectories N (0: the shipped checkpoint)")
        ax.set_ylabel(f"RMSE t={step} [mm]")
        ax.legend(fontsize=8)
    fig.suptitle("train --init shipped --preset adapt on N trajectories of table friction 0.4", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
