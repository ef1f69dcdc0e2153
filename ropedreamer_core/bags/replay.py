"""Offline use of recorded bags: ``bag2data`` (bags -> a training dataset) and ``score-bag``
(recorded forecasts against the states that actually followed)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ropedreamer_core.bags.reader import FORECAST, RopeBag, Transitions, pair_transitions, read_rope_bag
from ropedreamer_core.data import manifest as manifest_io
from ropedreamer_core.evaluation.metrics import rmse_mm, topology_matches


def link_length_of(states: np.ndarray) -> float:
    """The rope's link length [m], the median distance between consecutive points (to 1 um)."""
    return round(float(np.median(np.linalg.norm(np.diff(states, axis=-2), axis=-1))), 6)


def bags_to_dataset(
    bags: list[str | os.PathLike], out_dir: str | os.PathLike, actions_per_trajectory: int = 20, seed: int = 0
) -> dict:
    """Cut the paired transitions of ``bags`` into trajectories of ``actions_per_trajectory``
    actions and write them in the generator's dataset format; returns the manifest plus a
    ``replay`` record (runs, trajectories, dropped transitions, warnings)."""
    if actions_per_trajectory <= 0:
        raise ValueError(f"actions per trajectory must be positive, got {actions_per_trajectory}")
    states, actions, notes, lengths, dropped, resets = [], [], [], [], 0, 0
    for path in bags:
        bag = read_rope_bag(path)
        pairs = pair_transitions(bag)
        notes += bag.warnings + pairs.report
        dropped += pairs.dropped
        resets += pairs.resets
        for run_states, run_actions, _ in pairs.runs:
            lengths.append(len(run_actions))
            for start in range(0, len(run_actions) - actions_per_trajectory + 1, actions_per_trajectory):
                states.append(run_states[start : start + actions_per_trajectory + 1])
                actions.append(run_actions[start : start + actions_per_trajectory])
    if not states:
        raise ValueError(
            f"no run of {actions_per_trajectory} consecutive transitions in the bag(s) "
            f"(runs of {lengths or 'no'} actions); "
            "use a smaller --actions-per-trajectory"
        )
    if len({s.shape for s in states}) > 1:
        raise ValueError("the bags hold ropes of different sizes; convert them separately")
    states, actions = np.stack(states).astype(np.float32), np.stack(actions).astype(np.float32)
    n, n_points = len(states), states.shape[2]
    rope = manifest_io.rope_record(n_points, link_length_of(states))
    spec = {
        "source": "bags",
        "bags": [str(b) for b in bags],
        "actions_per_trajectory": actions_per_trajectory,
        "seed": seed,
    }
    out = Path(out_dir)
    manifest_io.prepare_directory(out, spec, rope)
    manifest_io.write_shard(out / manifest_io.shard_name(0), np.arange(n), states, actions, [])
    replay = {"runs": lengths, "trajectories": n, "dropped_transitions": dropped, "resets": resets, "notes": notes}
    return manifest_io.finalize(out, spec, 1, rope, extra={"replay": replay})


def forecast_truth(pairs: Transitions, stamp) -> tuple[np.ndarray, np.ndarray] | None:
    """States and actions that followed the state stamped ``stamp``: ``(H', L, 3)``, ``(H', 3)``."""
    for run_states, run_actions, stamps in pairs.runs:
        for i, s in enumerate(stamps):
            if s == stamp:
                return run_states[i + 1 :], run_actions[i:]
    return None


def score_bag(path: str | os.PathLike, out_dir: str | os.PathLike) -> dict:
    """Score every recorded ``/rope/forecast`` of the bag; writes ``score.json`` and figures."""
    from ropedreamer_core.plots import plot_rmse_per_step, plot_topology_per_step

    bag: RopeBag = read_rope_bag(path)
    if FORECAST not in bag.topics:
        raise ValueError(f"{path} has no {FORECAST} topic to score")
    pairs = pair_transitions(bag)
    horizon = max((len(f.positions) for _, f in bag.forecasts), default=0)
    errors = np.full((len(bag.forecasts), horizon), np.nan)
    matches = np.full((len(bag.forecasts), horizon), np.nan)
    notes = list(bag.warnings)
    for k, (_, forecast) in enumerate(bag.forecasts):
        found = forecast_truth(pairs, forecast.stamp)
        if found is None:
            notes.append(
                f"forecast {k}: its start state "
                f"(stamp {forecast.stamp.sec}.{forecast.stamp.nanosec:09d}) is not in a recorded run"
            )
            continue
        truth, _ = found
        steps = min(len(truth), len(forecast.positions))
        if steps < len(forecast.positions):
            notes.append(
                f"forecast {k}: only {steps} of its {len(forecast.positions)} steps were followed by recorded states"
            )
        if steps == 0:
            continue
        errors[k, :steps] = rmse_mm(forecast.positions[:steps], truth[:steps])
        matches[k, :steps] = topology_matches(forecast.positions[None, :steps], truth[None, :steps])[0]
    scored = ~np.isnan(errors[:, 0]) if horizon else np.zeros(0, dtype=bool)
    if not scored.any():
        raise ValueError(
            f"{path}: no forecast could be paired with the states that followed it ({'; '.join(notes[-3:])})"
        )
    result = {
        "bag": str(path),
        "forecasts": int(len(bag.forecasts)),
        "scored": int(scored.sum()),
        "rmse_mm_mean": np.nanmean(errors[scored], axis=0).round(3).tolist(),
        "topology_accuracy": np.nanmean(matches[scored], axis=0).round(4).tolist(),
        "scored_per_step": (~np.isnan(errors[scored])).sum(0).tolist(),
        "dropped_transitions": pairs.dropped,
        "resets": pairs.resets,
        "notes": notes + pairs.report,
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "score.json").write_text(json.dumps(result, indent=1) + "\n")
    steps_ok = np.array(result["scored_per_step"]) > 0
    rmse_rows = errors[scored][:, steps_ok]
    plot_rmse_per_step(
        {f"recorded forecasts ({Path(path).name})": np.where(np.isnan(rmse_rows), np.nanmean(rmse_rows, 0), rmse_rows)},
        out / "rmse_per_step.png",
        title="recorded forecasts vs. what followed",
    )
    plot_topology_per_step(
        {"recorded forecasts": np.array(result["topology_accuracy"])[steps_ok]}, out / "topology_per_step.png"
    )
    return result
