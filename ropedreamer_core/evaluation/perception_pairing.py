"""How the perception front end and the pairing rule do on a tracker's stream: mis-pairings and refusals.

A recorded trajectory (states ``(T+1, L, 3)`` [m], actions ``(T, 3)``) is replayed as a robot's
perception and controller would send it: each settled rope as ``frames`` frames of ``n_points``
points at equal arc lengths along it, each point with Gaussian noise of ``sigma_m`` per axis,
numbered from the other end with probability ``flip_probability`` per settled rope; then the
action that follows it, bare (``[segment, dx, dy]``, no labels). The stream goes through
:class:`~ropedreamer_core.perception.PerceptionFrontEnd` and
:class:`~ropedreamer_core.pairing.Pairing`, as in the predictor.

Every step the pairing makes is checked against the truth: each frame's stamp names the
recorded state it shows, and a step is a *mis-pairing* when its action is not the one that
produced that state. Actions and states the pairing
could not pair are *refusals* (dropped, never mis-paired: what the rule promises).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ropedreamer_core.evaluation.metrics import rmse_mm
from ropedreamer_core.messages.codec import ExecutedAction
from ropedreamer_core.pairing import Dropped, Pairing, Step
from ropedreamer_core.perception import SETTLE_FRAMES, PerceptionFrontEnd


def tracker_frame(rope: np.ndarray, n_points: int, sigma_m: float, rng: np.random.Generator) -> np.ndarray:
    """``n_points`` points ``(N, 3)`` [m] at equal arc lengths along ``rope`` ``(L, 3)``, plus noise."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(rope, axis=0), axis=1))])
    targets = np.linspace(0.0, arc[-1], n_points)
    points = np.stack([np.interp(targets, arc, rope[:, axis]) for axis in range(3)], axis=1)
    return points + rng.normal(0.0, sigma_m, points.shape)


def tracker_frames(
    rope: np.ndarray, n_points: int, sigma_m: float, frames: int, flip: bool, rng: np.random.Generator
) -> list[np.ndarray]:
    """``frames`` tracker frames ``(N, 3)`` [m] of one settled ``rope`` ``(L, 3)`` (:func:`tracker_frame`
    each), numbered from its far end when ``flip``."""
    made = [tracker_frame(rope, n_points, sigma_m, rng) for _ in range(frames)]
    return [points[::-1] for points in made] if flip else made


@dataclasses.dataclass
class PairingCounts:
    """What one replay gave: actions sent and lost, steps paired (right and wrong), refusals,
    frames sent numbered from the other end and frames the front end turned round."""

    actions: int = 0
    lost: int = 0
    steps: int = 0
    mispaired: int = 0
    dropped: int = 0
    refused_frames: int = 0
    flips_sent: int = 0
    flips_undone: int = 0

    def add(self, other: PairingCounts) -> None:
        for field in dataclasses.fields(self):
            setattr(self, field.name, getattr(self, field.name) + getattr(other, field.name))


def replay_trajectory(
    states: np.ndarray,
    actions: np.ndarray,
    link_length_m: float,
    n_points: int,
    sigma_m: float,
    frames: int,
    held_point_tolerance_m: float,
    rng: np.random.Generator,
    flip_probability: float = 0.0,
    loss_probability: float = 0.0,
) -> PairingCounts:
    """Replay one trajectory as a tracker's stream (module docstring) and count.

    ``loss_probability``: each action message is lost on the way with this probability (the
    pairing must then drop, not mis-pair, the state it produced)."""
    # as a predictor set up for this tracker (perception_frames 1 when it sends one frame per rope)
    front = PerceptionFrontEnd(states.shape[1], link_length_m, settle_frames=min(frames, SETTLE_FRAMES))
    pairing = Pairing(held_point_tolerance_m)
    counts = PairingCounts(actions=len(actions))
    events = []
    for t, rope in enumerate(states):
        flip = t > 0 and rng.random() < flip_probability
        counts.flips_sent += frames * flip
        for frame, points in enumerate(tracker_frames(rope, n_points, sigma_m, frames, flip, rng)):
            try:
                made = front.add_frame(points, (t, frame))  # stamp: which state
            except ValueError:
                counts.refused_frames += 1
                continue
            if made is not None:
                events += pairing.add_state(*made)
        if t < len(actions):
            if rng.random() < loss_probability:
                counts.lost += 1
            else:
                front.action_executed(actions[t])
                events += pairing.add_action(ExecutedAction(actions[t]))
    events += pairing.flush()
    counts.flips_undone = front.flips
    for event in events:
        if isinstance(event, Step):
            counts.steps += 1
            shown = event.stamp[0]  # the recorded state the step's frames showed
            if shown == 0 or not np.array_equal(event.action, actions[shown - 1]):
                counts.mispaired += 1
        elif isinstance(event, Dropped):
            counts.dropped += 1
    return counts


def pairing_report(
    states: np.ndarray,
    actions: np.ndarray,
    link_length_m: float,
    n_points: int,
    sigmas_m: list[float],
    frames: int,
    held_point_tolerance_m: float,
    flip_probability: float,
    loss_probability: float,
    seed: int,
) -> list[dict]:
    """One row per noise level: the counts over every trajectory ``states (K, T+1, L, 3)``."""
    rows = []
    for sigma_m in sigmas_m:
        rng = np.random.default_rng(seed)
        total = PairingCounts()
        for trajectory_states, trajectory_actions in zip(states, actions):
            total.add(
                replay_trajectory(
                    trajectory_states,
                    trajectory_actions,
                    link_length_m,
                    n_points,
                    sigma_m,
                    frames,
                    held_point_tolerance_m,
                    rng,
                    flip_probability,
                    loss_probability,
                )
            )
        rows.append({"sigma_mm": 1e3 * sigma_m, **dataclasses.asdict(total)})
    return rows


def perceived_forecast_rmse_mm(
    forecaster,
    states: np.ndarray,
    actions: np.ndarray,
    n_points: int,
    sigma_m: float,
    frames: int,
    starts: tuple[int, ...],
    seed: int,
    warmup: int = 5,
    horizon: int = 50,
) -> np.ndarray:
    """RMSE [mm] per step ``(rollouts, horizon)`` of ``forecaster``'s open-loop forecasts when its
    ``warmup`` observed states come from a tracker (``frames`` noisy frames of ``n_points`` points
    per settled rope, through the predictor's :class:`~ropedreamer_core.perception.RopeInput` and
    pairing, bare actions; a frame the front end refuses is skipped, as the predictor skips it);
    ``sigma_m`` 0 feeds the recorded states as they are (the clean reference). One rollout per
    trajectory of ``states (K, T+1, L, 3)`` and start in ``starts``; NaN for a rollout whose
    warm-up does not pair into ``warmup`` states."""
    from ropedreamer_core.history import ObservationHistory
    from ropedreamer_core.perception import PERCEPTION_HELD_POINT_TOLERANCE_M, RopeInput

    link_length_m = forecaster.link_length_m
    errors = []
    for k, (trajectory_states, trajectory_actions) in enumerate(zip(states, actions)):
        for start in starts:
            rng = np.random.default_rng([seed, k, start])
            mode = "perception" if sigma_m > 0 else "exact"
            ropes = RopeInput(states.shape[2], link_length_m, mode, settle_frames=min(frames, SETTLE_FRAMES))
            history = ObservationHistory(warmup, PERCEPTION_HELD_POINT_TOLERANCE_M)
            for t in range(start, start + warmup):
                for frame in range(frames):
                    rope = trajectory_states[t]
                    points = tracker_frame(rope, n_points, sigma_m, rng) if sigma_m > 0 else rope
                    try:
                        made, _ = ropes.state(points, (t, frame))
                    except ValueError:  # refused, as the predictor refuses it: the other frames may do
                        continue
                    if made is not None:
                        history.add_state(*made)
                if t < start + warmup - 1:
                    ropes.front_end.action_executed(trajectory_actions[t])
                    history.add_action(ExecutedAction(trajectory_actions[t]))
            window = history.window()
            if len(window.states) != warmup:  # the predictor would forecast from fewer states
                errors.append(np.full(horizon, np.nan))
                continue
            belief = forecaster.observe(window.states[None], window.actions[None])
            plan = trajectory_actions[start + warmup - 1 : start + warmup - 1 + horizon]
            predicted = forecaster.forecast_poses(belief, plan[None])[0][0].numpy()
            truth = trajectory_states[start + warmup : start + warmup + horizon]
            errors.append(rmse_mm(predicted, truth))
    return np.array(errors)
