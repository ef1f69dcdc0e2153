"""Offline use of recorded bags: ``bag2data`` (bags -> a training dataset) and ``score-bag``
(recorded forecasts against the states that actually followed)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ropedreamer_core.bags.reader import (
    FORECAST,
    RopeBag,
    Transitions,
    pair_transitions,
    plans_of_forecasts,
    read_rope_bag,
)
from ropedreamer_core.data import manifest as manifest_io
from ropedreamer_core.evaluation.metrics import coverage, rmse_mm, topology_matches
from ropedreamer_core.perception import RopeInput


def link_length_of(states: np.ndarray) -> float:
    """The rope's link length [m], the median distance between consecutive points (to 1 um)."""
    return round(float(np.median(np.linalg.norm(np.diff(states, axis=-2), axis=-1))), 6)


def bags_to_dataset(
    bags: list[str | os.PathLike],
    out_dir: str | os.PathLike,
    actions_per_trajectory: int = 20,
    seed: int = 0,
    rope_points: int = 0,
    link_length_m: float = 0.01,
) -> dict:
    """Cut the paired transitions of ``bags`` into trajectories of ``actions_per_trajectory``
    actions and write them in the generator's dataset format; returns the manifest plus a
    ``replay`` record (runs, trajectories, dropped transitions, warnings). ``rope_points`` L > 0:
    the recorded ropes are a perception system's, made the model's ropes of L points
    ``link_length_m`` apart by the perception front end (:class:`~ropedreamer_core.perception.RopeInput`,
    ``auto``), as the predictor makes them online."""
    if actions_per_trajectory <= 0:
        raise ValueError(f"actions per trajectory must be positive, got {actions_per_trajectory}")
    states, actions, notes, lengths, dropped, resets = [], [], [], [], 0, 0
    for path in bags:
        bag = read_rope_bag(path)
        pairs = pair_transitions(bag, RopeInput(rope_points, link_length_m) if rope_points else None)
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
    rope = manifest_io.rope_record(n_points, link_length_m if rope_points else link_length_of(states))
    spec = {
        "source": "bags",
        "bags": [str(b) for b in bags],
        "actions_per_trajectory": actions_per_trajectory,
        "seed": seed,
    }
    if rope_points:  # only then: datasets converted before keep their specs
        spec["perceived"] = {"rope_points": rope_points, "link_length_m": link_length_m}
    out = Path(out_dir)
    manifest_io.prepare_directory(out, spec, rope)
    manifest_io.write_shard(out / manifest_io.shard_name(0), np.arange(n), states, actions, [])
    replay = {"runs": lengths, "trajectories": n, "dropped_transitions": dropped, "resets": resets, "notes": notes}
    return manifest_io.finalize(out, spec, 1, rope, extra={"replay": replay})


def forecast_truth(pairs: Transitions, stamp) -> tuple[np.ndarray, np.ndarray] | None:
    """States and actions that followed the state stamped ``stamp`` (or refreshed with that stamp):
    ``(H', L, 3)``, ``(H', 3)``."""
    stamp = pairs.refreshed.get(stamp, stamp)
    for run_states, run_actions, stamps in pairs.runs:
        for i, s in enumerate(stamps):
            if s == stamp:
                return run_states[i + 1 :], run_actions[i:]
    return None


def executed_prefix(plan: np.ndarray, actions: np.ndarray) -> int:
    """How many leading rows of ``plan (H, 3)`` the executed ``actions (H', 3)`` repeat exactly."""
    n = min(len(plan), len(actions))
    same = np.all(np.isclose(plan[:n], actions[:n], rtol=0.0, atol=1e-12), axis=1)
    return int(n if same.all() else np.argmin(same))


def _mean_per_step(values: np.ndarray) -> np.ndarray:
    """Mean over rows of ``values (n, H)`` ignoring NaN; NaN for steps no row reached."""
    counts = (~np.isnan(values)).sum(0)
    return np.where(counts > 0, np.nansum(values, 0) / np.maximum(counts, 1), np.nan)


def score_bag(
    path: str | os.PathLike, out_dir: str | os.PathLike, rope_points: int = 0, link_length_m: float = 0.01
) -> dict:
    """Score the recorded ``/rope/forecast`` messages of the bag; writes ``score.json`` and figures.

    ``rope_points`` L > 0: the recorded ropes are a perception system's, made the model's ropes
    of L points ``link_length_m`` apart by the perception front end, as the predictor made them
    online (:func:`bags_to_dataset`); the forecasts are scored against those.

    A forecast is scored over the steps its own plan ran from its start state: the bag's plan
    record (``/rope/forecast/plan``) says which plan it answered, the executed actions after its
    start state say how many of that plan's rows ran (all, or fewer when a newer plan preempted
    it); a forecast whose plan did not run from its start state is not scored, and reported.
    Bags without plan records are scored against whatever followed the start state, and say so.
    Where the predictor published a forecast's spread (``/rope/forecast/spread``, matched by plan
    id and start state), ``spread_coverage_90`` is, per step, the share of true rope points
    inside its 90% radius around the forecast: about 0.9 for a calibrated model.
    """
    from ropedreamer_core.plots import plot_rmse_per_step, plot_topology_per_step

    bag: RopeBag = read_rope_bag(path)
    if FORECAST not in bag.topics:
        raise ValueError(f"{path} has no {FORECAST} topic to score")
    pairs = pair_transitions(bag, RopeInput(rope_points, link_length_m) if rope_points else None)
    horizon = max((len(f.positions) for _, f in bag.forecasts), default=0)
    errors = np.full((len(bag.forecasts), horizon), np.nan)
    matches = np.full((len(bag.forecasts), horizon), np.nan)
    notes = list(bag.warnings)
    plans = plans_of_forecasts(bag)
    spreads: dict[tuple[str, object], list[np.ndarray]] = {}
    for _, identity, stamp, radius in bag.forecast_spreads:
        spreads.setdefault((identity, stamp), []).append(radius)
    covered = np.full((len(bag.forecasts), horizon), np.nan)
    counts = {"plan_did_not_run": 0, "preempted": 0, "unverified": 0}
    for k, (_, forecast) in enumerate(bag.forecasts):
        found = forecast_truth(pairs, forecast.stamp)
        if found is None:
            notes.append(
                f"forecast {k}: its start state "
                f"(stamp {forecast.stamp.sec}.{forecast.stamp.nanosec:09d}) is not in a recorded run"
            )
            continue
        truth, actions = found
        wanted = len(forecast.positions)
        if plans[k] is None:
            counts["unverified"] += 1
        elif len(actions):
            identity, plan = plans[k]
            ran = executed_prefix(plan, actions)
            if ran == 0:
                counts["plan_did_not_run"] += 1
                notes.append(f"forecast {k}: plan {identity} did not run from its start state: not scored")
                continue
            if ran < min(len(plan), len(actions)):
                counts["preempted"] += 1
                notes.append(f"forecast {k}: plan {identity} ran {ran} of its {len(plan)} steps: scored those")
                wanted = min(wanted, ran)
        steps = min(len(truth), wanted)
        if steps < wanted:
            notes.append(f"forecast {k}: only {steps} of its {wanted} steps were followed by recorded states")
        if steps == 0:
            continue
        errors[k, :steps] = rmse_mm(forecast.positions[:steps], truth[:steps])
        radius = spreads.get((plans[k][0], forecast.stamp), [None]).pop(0) if plans[k] else None
        if radius is not None and radius.shape == forecast.positions.shape[:2]:
            covered[k, :steps] = coverage(
                forecast.positions[None, :steps], radius[None, None, :steps], truth[None, :steps]
            )[0]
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
        "not_scored_plan_did_not_run": counts["plan_did_not_run"],
        "scored_preempted": counts["preempted"],
        "scored_unverified": counts["unverified"],
        "rmse_mm_mean": _mean_per_step(errors[scored]).round(3).tolist(),
        "topology_accuracy": _mean_per_step(matches[scored]).round(4).tolist(),
        "scored_per_step": (~np.isnan(errors[scored])).sum(0).tolist(),
        "spread_scored": int((~np.isnan(covered[scored, 0])).sum()) if horizon else 0,
        "dropped_transitions": pairs.dropped,
        "resets": pairs.resets,
        "notes": notes + pairs.report,
    }
    if result["spread_scored"]:  # the share of true points inside the published 90% radius
        result["spread_coverage_90"] = _mean_per_step(covered[scored]).round(4).tolist()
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
