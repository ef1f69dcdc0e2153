"""``ropedreamer evaluate``: the open-loop protocol over the test split for several checkpoints.

Writes ``report.json`` (per-step RMSE mean/std [mm], topology accuracy, link-length error [mm],
latency, rollout count),
``report.md`` (the table, with the "no change" reference: the last observed state held for
all 50 steps) and figures into the report directory: ``rmse_per_step.png`` (every model),
``rmse_vs_<family>.png`` (RopeDreamer against each baseline family present, as in the paper's
figure 3), ``topology_per_step.png``, ``latency.png`` (log scale) and ``overlay_t20.png`` (one
rollout with a loop at step 20: truth black, RopeDreamer red, GA-Net blue, IN-BiLSTM green).

With several checkpoints, ``paired`` (and a table) gives each one's RMSE minus the first one's on
the same rollouts, with a standard error over the trajectories they start in: which gaps between
rows the rollouts resolve.

With noise levels, each model also forecasts the same rollouts from warm-up ropes with Gaussian
sensor noise (σ per axis, seeded by :data:`NOISE_SEED`; the truth stays clean), and the report's
``noise`` table gives each noisy RMSE as a ratio to the same model's clean one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.evaluation.calibration import REPORTED_QUANTILES, sampled_spreads, uncertainty_metrics
from ropedreamer_core.evaluation.metrics import (
    accuracy_on_crossing_states,
    has_crossing,
    link_error_mm,
    paired_difference_mm,
    rmse_mm,
    topology_matches,
)
from ropedreamer_core.evaluation.open_loop import (
    HORIZON,
    ROLLOUT_STRIDE,
    WARMUP,
    open_loop_forecasts,
    reconstructions,
    rollout_starts,
)
from ropedreamer_core.evaluation.physics import physics_forecasts, scene_of
from ropedreamer_core.models.bench import median_seconds
from ropedreamer_core.models.checkpoint import load_checkpoint
from ropedreamer_core.models.forecaster import Forecaster
from ropedreamer_core.models.frames import reverse_chain
from ropedreamer_core.models.registry import FAMILIES, family_of, parameter_count
from ropedreamer_core.uncertainty import QUANTILES

TABLE_STEPS = (1, 10, 30, 50)
CROSSING_STEPS = (10, 50)
"""Steps of the table's topology accuracy on the forecasts whose true state has a crossing."""
NO_CHANGE = "no change (last observed state)"
PHYSICS = "physics (re-simulated from the last observed state)"
NOISE_SEED = 0
NOISE_STEPS = (1, 10, 50)
"""Steps of the noise table."""


def noisy_copy(states: np.ndarray, sigma_mm: float, seed: int = NOISE_SEED) -> np.ndarray:
    """``states`` with Gaussian noise of ``sigma_mm`` [mm] per axis on every point (seeded)."""
    noise = np.random.default_rng([seed, round(1000 * sigma_mm)]).standard_normal(states.shape)
    return (states + 1e-3 * sigma_mm * noise).astype(states.dtype)


def step_latency_ms(forecaster: Forecaster, states: np.ndarray, actions: np.ndarray, repeats: int = 200) -> float:
    """Median wall time of one forecast step at batch 1 (decoded to rope points), warm."""
    latent = forecaster.observe(states[:1, :WARMUP], actions[:1, : WARMUP - 1])
    plan = actions[:1, WARMUP - 1 : WARMUP]
    return 1e3 * median_seconds(lambda: forecaster.forecast(latent, plan), repeats, warmup=20)


def forecast_metrics(predicted: np.ndarray, truth: np.ndarray, crossing: np.ndarray) -> dict:
    """Per-step RMSE mean/std [mm] and topology accuracy (all states, and the states with a
    crossing) of forecasts ``predicted`` against ``truth``, both ``(R, H, L, 3)``."""
    rmse, topology = rmse_mm(predicted, truth), topology_matches(predicted, truth)
    return {
        "rmse_mm_mean": rmse.mean(0).round(3).tolist(),
        "rmse_mm_std": rmse.std(0).round(3).tolist(),
        "topology_accuracy": topology.mean(0).round(4).tolist(),
        "topology_accuracy_crossing_states": accuracy_on_crossing_states(topology, crossing),
    }


def evaluate(
    data_dir: str | os.PathLike,
    checkpoints: list[str],
    out_dir: str | os.PathLike,
    max_rollouts: int = 500,
    split: str = "test",
    progress: Callable[[int, int], None] | None = None,
    physics: bool = False,
    workers: int = 1,
    physics_progress: Callable[[int, int], None] | None = None,
    reversed_: bool = False,
    noise_mm: tuple[float, ...] = (),
    denoise: bool = True,
    samples: int = 0,
) -> dict:
    """Evaluate every checkpoint on the same rollouts; writes ``report.json``, ``report.md`` and
    the figures (:func:`write_figures`) and returns the report dict. With ``physics`` the
    rollouts are also re-simulated (:mod:`ropedreamer_core.evaluation.physics`, ``workers``
    processes) as a reference row; ``physics_progress(done, total)`` counts its rollouts. With
    ``reversed_`` every rope is numbered from its other end first (:func:`reverse_chain`): the
    same rollouts, to check that forecasts do not depend on which end a rope's point 0 is.
    ``noise_mm``: sensor noise levels [mm] for the noise table (module docstring); ``denoise``
    False feeds the models the noisy ropes as they are, without the chain fit (:class:`ModelIO`), to
    measure what it gains.
    ``samples`` n > 0: the stochastic models also forecast n samples per rollout from their prior,
    and the report's ``uncertainty`` record measures their calibration
    (:mod:`ropedreamer_core.evaluation.calibration`; ``reliability_<run>.png``, and
    ``spread_band_<run>.png``: a typical rollout and its 90% band from above)."""
    repeated = sorted({str(path) for path in checkpoints if checkpoints.count(path) > 1})
    if repeated:
        raise ValueError(f"checkpoint {repeated[0]} is given twice")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dataset = load_dataset(data_dir)
    states, actions = dataset.subset(split)
    if len(states) == 0:
        raise ValueError(f"{data_dir} has no {split} trajectories")
    if reversed_:
        every = torch.ones(len(states), dtype=torch.bool)
        states, actions = (a.numpy() for a in reverse_chain(torch.from_numpy(states), torch.from_numpy(actions), every))
    starts = rollout_starts(len(states), states.shape[1], WARMUP, HORIZON, ROLLOUT_STRIDE, limit=max_rollouts)
    truth = states[starts[:, :1], starts[:, 1:2] + WARMUP + np.arange(HORIZON)]  # (R, H, L, 3)
    crossing = has_crossing(truth)  # (R, H)
    report = {
        "data": str(data_dir),
        "split": split,
        "reversed": reversed_,
        "denoise": denoise,
        "rollouts": int(len(starts)),
        "rollouts_requested": max_rollouts,
        "warmup": WARMUP,
        "horizon": HORIZON,
        "true_states_with_crossings": round(float(crossing.mean()), 4),
        "models": {},
    }
    forecasts, per_rollout = {}, {}
    for i, path in enumerate(checkpoints):
        checkpoint = load_checkpoint(path)
        checkpoint.check_rope(dataset.n_segments, dataset.link_length_m)
        checkpoint.io.denoise = denoise
        forecaster = checkpoint.forecaster()
        predicted, _ = open_loop_forecasts(forecaster, states, actions, starts)
        run = Path(path).parent.name
        label = checkpoint.name if run == checkpoint.name else f"{checkpoint.name} ({run})"
        if label in forecasts:  # e.g. best.pt and last.pt of one run
            label = f"{checkpoint.name} ({path})"
        forecasts[label] = predicted
        per_rollout[label] = rmse_mm(predicted, truth)
        entry = {
            "checkpoint": str(path),
            "family": family_of(checkpoint.model.config),
            "parameters": parameter_count(checkpoint.model),
            **forecast_metrics(predicted, truth, crossing),
            "link_error_mm_mean": link_error_mm(predicted, dataset.link_length_m).mean(0).round(3).tolist(),
            "step_latency_ms_batch1": round(step_latency_ms(forecaster, states, actions), 3),
            "threads": torch.get_num_threads(),
        }
        if hasattr(checkpoint.model, "decode_recon"):
            recon = rmse_mm(*reconstructions(forecaster, states, actions, starts))
            entry["recon_mm_mean"], entry["recon_mm_std"] = round(float(recon.mean()), 3), round(float(recon.std()), 3)
        if samples and forecaster.samples:
            spread, rms, seconds = sampled_spreads(forecaster, states, actions, starts, samples)
            record = uncertainty_metrics(spread, rms, truth, entry["rmse_mm_mean"], checkpoint.calibration)
            entry["uncertainty"] = {"samples": samples, "seconds_per_rollout": round(seconds, 4), **record}
            from ropedreamer_core.plots import plot_reliability, plot_spread_band

            plot_reliability(record, out / f"reliability_{run}.png", title=f"{label}: {samples} samples per rollout")
            shown = checkpoint.calibration.apply(spread) if checkpoint.calibration else spread
            median = int(np.argsort(rmse_mm(spread.mean, truth)[:, -1])[len(truth) // 2])  # a typical rollout
            radius90 = shown.radius[median, QUANTILES.index(0.9)]
            plot_spread_band(
                spread.mean[median], radius90, truth[median], (10, 50), out / f"spread_band_{run}.png",
                title=f"{label}: rollout {median}, the median error at t=50",
            )  # fmt: skip
        if noise_mm:
            entry["noise"] = noise_table(forecaster, states, actions, starts, truth, noise_mm, entry["rmse_mm_mean"])
        report["models"][label] = entry
        if progress:
            progress(i + 1, len(checkpoints))
    if len(per_rollout) > 1:
        report["paired"] = paired_table(per_rollout, starts[:, 0])
    # reference: the rope does not move (the last warm-up state, repeated)
    still = np.repeat(states[starts[:, 0], starts[:, 1] + WARMUP - 1][:, None], HORIZON, axis=1)
    report["reference"] = {NO_CHANGE: forecast_metrics(still, truth, crossing)}
    forecasts[NO_CHANGE] = still
    if physics:
        setup = scene_of(dataset.manifest)
        if setup is None:
            raise ValueError(f"{data_dir} was not generated by the simulator: no scene to re-simulate")
        last = states[starts[:, 0], starts[:, 1] + WARMUP - 1]
        plans = actions[starts[:, :1], starts[:, 1:2] + WARMUP - 1 + np.arange(HORIZON)]
        resimulated, seconds, unstable = physics_forecasts(*setup, last, plans, workers, physics_progress)
        kept = ~np.isnan(resimulated).any(axis=(1, 2, 3))
        entry = forecast_metrics(resimulated[kept], truth[kept], crossing[kept])
        entry.update(rollouts=int(kept.sum()), unstable=unstable, seconds_per_forecast=round(seconds, 3))
        report["reference"][PHYSICS] = entry
        if kept.all():
            forecasts[PHYSICS] = resimulated
    write_figures(report, forecasts, truth, crossing, out)
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    (out / "report.md").write_text(markdown_table(report))
    return report


def paired_table(per_rollout: dict[str, np.ndarray], trajectories: np.ndarray) -> dict:
    """Each model's RMSE [mm] minus the first model's on the same rollouts at :data:`TABLE_STEPS`
    (``per_rollout[label]`` is ``(R, H)``), with its standard error over the ``trajectories``
    ``(R,)`` the rollouts start in (:func:`paired_difference_mm`): which gaps the rollouts resolve."""
    (first, reference), *others = per_rollout.items()
    rows = {}
    for label, rmse in others:
        mean, error = paired_difference_mm(rmse, reference, trajectories)
        rows[label] = {
            "difference_mm": [_rounded_or_none(mean[s - 1]) for s in TABLE_STEPS],  # None: a diverged model
            "standard_error_mm": [_rounded_or_none(error[s - 1]) for s in TABLE_STEPS],  # None: one trajectory too
        }
    return {
        "against": first,
        "steps": list(TABLE_STEPS),
        "trajectories": int(len(np.unique(trajectories))),
        "rows": rows,
    }


def _rounded_or_none(value: float) -> float | None:
    return None if np.isnan(value) else round(float(value), 2)


def noise_table(
    forecaster: Forecaster,
    states: np.ndarray,
    actions: np.ndarray,
    starts: np.ndarray,
    truth: np.ndarray,
    noise_mm: tuple[float, ...],
    clean_rmse_mm: list[float],
) -> list[dict]:
    """Per noise level: RMSE mean [mm] at :data:`NOISE_STEPS` from noisy warm-up ropes, and its
    ratio to the clean RMSE ``clean_rmse_mm`` (per step) of the same rollouts."""
    rows = []
    for sigma in noise_mm:
        predicted, _ = open_loop_forecasts(forecaster, noisy_copy(states, sigma), actions, starts)
        rmse = rmse_mm(predicted, truth).mean(0)
        rows.append(
            {
                "sigma_mm": sigma,
                "steps": list(NOISE_STEPS),
                "rmse_mm": [round(float(rmse[s - 1]), 2) for s in NOISE_STEPS],
                "ratio": [round(float(rmse[s - 1] / clean_rmse_mm[s - 1]), 3) for s in NOISE_STEPS],
            }
        )
    return rows


def write_figures(
    report: dict, forecasts: dict[str, np.ndarray], truth: np.ndarray, crossing: np.ndarray, out: Path
) -> None:
    """``rmse_per_step.png``, ``rmse_vs_<family>.png`` (RopeDreamer against each baseline family),
    ``topology_per_step.png``, ``latency.png`` and ``overlay_t20.png`` (a rollout with a loop at
    step 20, the first model of each family) into ``out``."""
    from ropedreamer_core.plots import (
        plot_forecast_overlay,
        plot_latency_bars,
        plot_rmse_per_step,
        plot_topology_per_step,
    )

    models = report["models"]
    title = f"{_split_words(report)}: {report['rollouts']} rollouts, {report['warmup']} warm-up steps"
    curves = {k: rmse_mm(v, truth) for k, v in forecasts.items()}
    plot_rmse_per_step(curves, out / "rmse_per_step.png", title=title)
    families = {k: v["family"] for k, v in models.items()}
    ours = [k for k, f in families.items() if f.startswith("rssm")]
    for family in sorted({f for f in families.values() if not f.startswith("rssm")}) if ours else ():
        theirs = [k for k, f in families.items() if f == family]
        subset = {k: curves[k] for k in ours + theirs + [NO_CHANGE]}
        plot_rmse_per_step(subset, out / f"rmse_vs_{family}.png", title=title)
    plot_topology_per_step(
        {k: np.array(v["topology_accuracy"]) for k, v in models.items()}, out / "topology_per_step.png", title=title
    )
    plot_latency_bars(
        {k: v["step_latency_ms_batch1"] for k, v in models.items()},
        out / "latency.png",
        title=f"one forecast step at batch 1, {torch.get_num_threads()} threads",
    )
    shown = int(np.argmax(crossing[:, 19])) if crossing[:, 19].any() else 0
    firsts = {}  # the first model of each family, RopeDreamer first
    for family in FAMILIES:
        label = next((k for k, f in families.items() if f == family), None)
        if label is not None:
            firsts[label] = forecasts[label][shown]
    plot_forecast_overlay(truth[shown], firsts, [20], out / "overlay_t20.png", title=f"rollout {shown}")


def _split_words(report: dict) -> str:
    words = f"{report['split']} split of {report['data']}"
    return words + ", every rope numbered from its other end" if report.get("reversed") else words


def _or_dash(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def uncertainty_table(report: dict) -> list[str]:
    """Lines of the report's calibration table (models with an ``uncertainty`` record)."""
    rows = [(name, m["uncertainty"]) for name, m in report["models"].items() if m.get("uncertainty")]
    if not rows:
        return []
    steps = rows[0][1]["steps"]
    cells = [f"{int(100 * q)}% covers t={s}" for q in REPORTED_QUANTILES for s in steps]
    lines = [
        "",
        "Sampled forecasts: share of true points within the per-point 50% and 90% radii of the samples "
        "(calibrated: after the checkpoint's calibration), the sample mean's RMSE over the plain forecast's, "
        "and Spearman's correlation of spread and error across rollouts:",
        "",
        "| model | samples | " + " | ".join(cells) + " | mean/plain t=10 | t=50 | Spearman t=50 |",
        "|---|---|" + "---|" * (len(cells) + 3),
    ]
    for name, u in rows:
        quantiles = u["quantiles"]
        for key, words in (("coverage", ""), ("coverage_calibrated", ", calibrated")):
            if key not in u:
                continue
            shares = [u[key][quantiles.index(q)][s - 1] for q in REPORTED_QUANTILES for s in steps]
            ratios = dict(zip(u["steps"], u["sample_mean_over_plain"]))
            lines.append(
                f"| {name}{words} | {u['samples']} | "
                + " | ".join(f"{100 * c:.0f}%" for c in shares)
                + f" | {ratios[10]:.2f} | {ratios[50]:.2f} | {_or_dash(u['spread_error_spearman'][-1])} |"
            )
    return lines


def paired_lines(report: dict) -> list[str]:
    """The paired-difference table of a report with several models (empty otherwise)."""
    paired = report.get("paired")
    if not paired:
        return []
    lines = [
        "",
        f"Paired against {paired['against']}: the mean RMSE difference on the same rollouts ± its standard error "
        f"over their {paired['trajectories']} trajectories (negative: better):",
        "",
        "| model | " + " | ".join(f"Δ RMSE t={s} [mm]" for s in paired["steps"]) + " |",
        "|---|" + "---|" * len(paired["steps"]),
    ]
    for name, row in paired["rows"].items():
        cells = " | ".join(
            "-" if d is None else f"{d:+.1f}" + ("" if e is None else f" ± {e:.1f}")
            for d, e in zip(row["difference_mm"], row["standard_error_mm"])
        )
        lines.append(f"| {name} | {cells} |")
    return lines


def markdown_table(report: dict) -> str:
    """The report as a Markdown table: RMSE mean +- std and topology accuracy at TABLE_STEPS."""
    head = (
        " | ".join(f"RMSE t={s} [mm]" for s in TABLE_STEPS) + " | " + " | ".join(f"topology t={s}" for s in TABLE_STEPS)
    )
    head += " | " + " | ".join(f"topology on crossings t={s}" for s in CROSSING_STEPS)
    lines = [
        f"{report['rollouts']} rollouts ({_split_words(report)}), "
        f"{report['warmup']} warm-up steps; "
        f"{100 * report['true_states_with_crossings']:.0f}% of the true forecast states have crossings.",
        "",
        f"| model | {head} | posterior recon t=0 [mm] | link error t={TABLE_STEPS[-1]} [mm] | step latency [ms] |",
        "|---|" + "---|" * (2 * len(TABLE_STEPS) + len(CROSSING_STEPS) + 3),
    ]
    rows = list(report["models"].items()) + list(report.get("reference", {}).items())
    for name, m in rows:
        rmse = " | ".join(f"{m['rmse_mm_mean'][s - 1]:.1f} ± {m['rmse_mm_std'][s - 1]:.1f}" for s in TABLE_STEPS)
        topo = " | ".join(f"{100 * m['topology_accuracy'][s - 1]:.0f}%" for s in TABLE_STEPS)
        on_crossings = m.get("topology_accuracy_crossing_states", [None] * HORIZON)
        topo += " | " + " | ".join(
            "-" if on_crossings[s - 1] is None else f"{100 * on_crossings[s - 1]:.0f}%" for s in CROSSING_STEPS
        )
        recon = f"{m['recon_mm_mean']:.1f}" if "recon_mm_mean" in m else "-"
        latency = f"{m['step_latency_ms_batch1']:.2f}" if "step_latency_ms_batch1" in m else "-"
        if "seconds_per_forecast" in m:  # the physics reference: one simulated action
            latency = f"{1e3 * m['seconds_per_forecast'] / report['horizon']:.0f} (simulated)"
        links = f"{m['link_error_mm_mean'][TABLE_STEPS[-1] - 1]:.2f}" if "link_error_mm_mean" in m else "-"
        lines.append(f"| {name} | {rmse} | {topo} | {recon} | {links} | {latency} |")
    lines += paired_lines(report)
    lines += uncertainty_table(report)
    noisy = [(name, m["noise"]) for name, m in report["models"].items() if m.get("noise")]
    if noisy:
        smoothing = "chain-fitted by the model input" if report.get("denoise", True) else "fed as they are"
        lines += [
            "",
            f"Sensor noise on the warm-up ropes (σ per axis, {smoothing}); the ratio to the same model's clean RMSE:",
            "",
            "| model | σ [mm] | " + " | ".join(f"RMSE t={s} [mm] (ratio)" for s in NOISE_STEPS) + " |",
            "|---|---|" + "---|" * len(NOISE_STEPS),
        ]
        for name, rows in noisy:
            for row in rows:
                cells = " | ".join(f"{rmse:.1f} ({ratio:.2f}×)" for rmse, ratio in zip(row["rmse_mm"], row["ratio"]))
                lines.append(f"| {name} | {row['sigma_mm']:g} | {cells} |")
    return "\n".join(lines) + "\n"
