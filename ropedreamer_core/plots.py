"""Matplotlib figures (PNG, headless Agg backend). Axes in millimetres."""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from ropedreamer_core.topology import find_crossings


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_rope_states(states: Sequence[np.ndarray], titles: Sequence[str], path: str | os.PathLike) -> None:
    """One XY panel per rope state ``(L, 3)`` [m]: the rope coloured by height, segment 0 marked,
    crossings circled."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(states), figsize=(5.2 * len(states), 4.6), squeeze=False)
    for ax, state, title in zip(axes[0], states, titles):
        mm = 1e3 * np.asarray(state)
        points = ax.scatter(mm[:, 0], mm[:, 1], c=mm[:, 2], cmap="viridis", s=12, vmin=0, vmax=60, zorder=3)
        ax.plot(mm[:, 0], mm[:, 1], color="0.6", lw=1, zorder=2)
        ax.plot(mm[0, 0], mm[0, 1], "k^", ms=8, zorder=4, label="segment 0")
        crossings = find_crossings(state)
        for arc in crossings.arc_a:
            k, t = int(arc), arc - int(arc)
            xy = mm[k, :2] + t * (mm[k + 1, :2] - mm[k, :2])
            ax.plot(*xy, "o", mfc="none", mec="red", ms=14, mew=2, zorder=5)
        ax.set_title(f"{title}\n{len(crossings)} crossing(s)", fontsize=10)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    fig.colorbar(points, ax=axes[0].tolist(), label="height z [mm]", shrink=0.8)
    axes[0][0].legend(loc="best", fontsize=8)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_training_curves(
    history: Sequence[dict],
    path: str | os.PathLike,
    title: str = "",
    initial: float | None = None,
    best_epoch: int | None = None,
) -> None:
    """Training and validation loss (and their recon / pred / KL parts) per epoch, log scale;
    for runs that select on forecasts (``val_forecast_mm``) a third panel of the validation
    open-loop RMSE [mm]. ``best_epoch`` (the epoch best.pt holds; 0 or None: none of these) is
    circled; ``initial``: a fine-tune's starting weights' figure, a dotted line."""
    plt = _pyplot()
    epochs = [row["epoch"] for row in history]
    forecasts = "val_forecast_mm" in history[0]
    fig, axes = plt.subplots(1, 3 if forecasts else 2, figsize=(16 if forecasts else 11, 4))
    for split, style in (("train", "-"), ("val", "--")):
        axes[0].plot(epochs, [row[f"{split}_loss"] for row in history], style, color="k", label=f"{split} loss")
        for part, color in (("recon", "tab:blue"), ("pred", "tab:red"), ("kl", "tab:green")):
            if f"{split}_{part}" in history[0]:  # the one-step baselines have only pred
                axes[1].plot(
                    epochs, [row[f"{split}_{part}"] for row in history], style, color=color, label=f"{split} {part}"
                )
    key = "val_forecast_mm" if forecasts else "val_loss"
    chosen = axes[2] if forecasts else axes[0]
    if forecasts:
        chosen.plot(epochs, [row[key] for row in history], "--", color="tab:purple", label="val forecast")
        chosen.set_ylabel("open-loop RMSE, mean over steps [mm]")
    if initial is not None:
        chosen.axhline(initial, ls=":", color="gray", label="starting weights (best.pt until an epoch beats them)")
    if best_epoch:
        best = next(row for row in history if row["epoch"] == best_epoch)
        marker = dict(mfc="none", mec="red", ms=10, label=f"best (epoch {best['epoch']})")
        axes[0].plot(best["epoch"], best["val_loss"], "o", **marker)
        if forecasts:
            chosen.plot(best["epoch"], best[key], "o", **marker)
    for ax in axes:
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("loss (recon + pred + beta KL)")
    axes[1].set_ylabel("loss part")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_rmse_per_step(curves: dict[str, np.ndarray], path: str | os.PathLike, title: str = "") -> None:
    """Open-loop RMSE [mm] per forecast step: one line (mean) and band (+-1 std) per model;
    ``curves[name]`` is ``(R, H)`` per-rollout RMSE."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for name, rmse in curves.items():
        steps = np.arange(1, rmse.shape[1] + 1)
        mean, std = rmse.mean(0), rmse.std(0)
        (line,) = ax.plot(steps, mean, label=f"{name} ({rmse.shape[0]} rollouts)")
        ax.fill_between(steps, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    ax.set_ylim(bottom=0)
    _save_per_step(fig, ax, "RMSE [mm]", path, title)


def _save_per_step(fig, ax, ylabel: str, path: str | os.PathLike, title: str) -> None:
    """Shared finish of the per-forecast-step figures."""
    ax.set_xlabel("forecast step")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _pyplot().close(fig)


def plot_forecast_overlay(
    truth: np.ndarray, forecasts: dict[str, np.ndarray], steps: Sequence[int], path: str | os.PathLike, title: str = ""
) -> None:
    """XY overlay of true and forecast ropes at several forecast steps: ``truth (H, L, 3)``,
    ``forecasts[name] (H, L, 3)`` [m]; ``steps`` are 1-based forecast steps. Truth in black."""
    plt = _pyplot()
    colors = ["tab:red", "tab:blue", "tab:green", "tab:orange"]
    fig, axes = plt.subplots(1, len(steps), figsize=(4.6 * len(steps), 4.4), squeeze=False)
    for ax, step in zip(axes[0], steps):
        mm = 1e3 * truth[step - 1]
        ax.plot(mm[:, 0], mm[:, 1], "-", color="k", lw=2.5, label="truth")
        ax.plot(mm[0, 0], mm[0, 1], "k^", ms=7)
        for (name, forecast), color in zip(forecasts.items(), colors):
            f = 1e3 * forecast[step - 1]
            ax.plot(f[:, 0], f[:, 1], "-", color=color, lw=1.8, label=name)
            ax.plot(f[0, 0], f[0, 1], "^", color=color, ms=6)
        ax.set_title(f"step {step}: {len(find_crossings(truth[step - 1]))} true crossing(s)", fontsize=10)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_topology_per_step(curves: dict[str, np.ndarray], path: str | os.PathLike, title: str = "") -> None:
    """Topology accuracy (share of exact Gauss-code matches) per forecast step, ``(H,)`` each."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for name, accuracy in curves.items():
        ax.plot(np.arange(1, accuracy.size + 1), 100 * accuracy, label=name)
    ax.set_ylim(0, 100)
    _save_per_step(fig, ax, "topology accuracy [%]", path, title)


def plot_latency_bars(latencies_ms: dict[str, float], path: str | os.PathLike, title: str = "") -> None:
    """Single-step latency [ms] per model as bars on a log scale, the value on each bar."""
    plt = _pyplot()
    from matplotlib.ticker import FuncFormatter

    names = list(latencies_ms)
    fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(names), 4))
    bars = ax.bar(range(len(names)), [latencies_ms[n] for n in names], color="tab:gray")
    for bar, name in zip(bars, names):
        ax.annotate(
            f"{latencies_ms[name]:.2f}",
            (bar.get_x() + bar.get_width() / 2, bar.get_height()),
            ha="center",
            va="bottom",
            fontsize=8,
        )
    ax.set_xticks(range(len(names)), names, rotation=20, ha="right", fontsize=8)
    ax.set_yscale("log")
    ax.set_ylim(min(latencies_ms.values()) / 4, max(latencies_ms.values()) * 2)
    ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    ax.set_ylabel("single-step latency, batch 1 [ms]")
    ax.grid(alpha=0.3, axis="y", which="both")
    if title:
        ax.set_title(title, fontsize=10)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_learning_curve(
    sizes: np.ndarray,
    curves: dict[str, Sequence[float]],
    fits: dict[str, dict],
    extrapolate_to: int,
    path: str | os.PathLike,
    title: str = "",
) -> None:
    """Each curve against the number of training trajectories (log-log) with its fitted power
    law ``a * N^b`` drawn out to ``extrapolate_to``."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    line = np.geomspace(sizes[0], max(extrapolate_to, sizes[-1]), 50)
    for name, values in curves.items():
        (points,) = ax.plot(sizes, values, "o", label=name)
        fit = fits[name]
        ax.plot(line, fit["a"] * line ** fit["b"], "--", color=points.get_color(), alpha=0.7)
    ax.axvline(extrapolate_to, color="grey", lw=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("training trajectories")
    ax.set_ylabel("error [mm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_reliability(record: dict, path: str | os.PathLike, title: str = "") -> None:
    """Coverage of the sampled forecasts' q-radii against q, at the record's steps: raw (solid)
    and calibrated (dashed, when the record has it); the diagonal is calibrated."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.0, 4.6))
    quantiles = np.asarray(record["quantiles"])
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, label="calibrated")
    for k, step in enumerate(record["steps"]):
        color = f"C{k}"
        ax.plot(quantiles, np.asarray(record["coverage"])[:, step - 1], "o-", color=color, label=f"t={step}")
        if "coverage_calibrated" in record:
            fitted = np.asarray(record["coverage_calibrated"])[:, step - 1]
            ax.plot(quantiles, fitted, "s--", color=color, label=f"t={step}, calibrated")
    ax.set_xlabel("nominal share q of the samples within the radius")
    ax.set_ylabel("share of true points within it")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_spread_band(
    mean: np.ndarray,
    radius: np.ndarray,
    truth: np.ndarray,
    steps: Sequence[int],
    path: str | os.PathLike,
    title: str = "",
) -> None:
    """One rollout's sampled forecasts seen from above at ``steps`` (1-based): the samples' mean
    rope ``mean (H, L, 3)`` [m], the band of its 90% radius ``radius (H, L)`` [m] and the true
    rope ``truth (H, L, 3)`` [m]; axes in mm."""
    from ropedreamer_core.uncertainty import band_edges

    plt = _pyplot()
    fig, axes = plt.subplots(1, len(steps), figsize=(4.2 * len(steps), 4.0), squeeze=False)
    for ax, step in zip(axes[0], steps):
        left, right = band_edges(mean[step - 1], radius[step - 1])
        outline = 1e3 * np.concatenate([left, right[::-1]])[:, :2]
        ax.fill(outline[:, 0], outline[:, 1], color="C1", alpha=0.3, lw=0, label="90% spread")
        ax.plot(*(1e3 * mean[step - 1, :, :2]).T, color="C1", lw=1.5, label="sample mean")
        ax.plot(*(1e3 * truth[step - 1, :, :2]).T, color="k", lw=1.2, ls="--", label="truth")
        ax.set_aspect("equal")
        ax.set_title(f"t={step}", fontsize=10)
        ax.set_xlabel("x [mm]")
    axes[0][0].set_ylabel("y [mm]")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
