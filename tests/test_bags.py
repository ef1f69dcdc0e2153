"""Bags without ROS: writing, pairing states with executed actions, bag2data, score-bag, bad bags."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from ropedreamer_core.bags.reader import pair_transitions, read_rope_bag
from ropedreamer_core.bags.replay import bags_to_dataset, score_bag
from ropedreamer_core.bags.writer import BagWriter
from ropedreamer_core.cli import main
from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.history import ObservationHistory
from ropedreamer_core.messages.codec import (
    Stamp,
    encode_action_plan,
    encode_executed_action,
    encode_forecast,
    encode_plan_record,
    encode_pose_array,
    encode_spread,
)
from ropedreamer_core.sim import RopeSceneConfig, RopeSimulator
from ropedreamer_core.sim.protocol import run_trajectory, sample_trajectory_plan
from ropedreamer_core.training.trainer import TrainConfig, train

MS = 1_000_000


@pytest.fixture(scope="module")
def trajectory():
    """40 held actions of a 10-segment rope: states (41, 10, 3), actions (40, 3)."""
    sim = RopeSimulator(RopeSceneConfig(n_segments=10))
    return run_trajectory(sim, sample_trajectory_plan(np.random.default_rng(2), 10, 40))


def write_recording(
    path,
    states,
    actions,
    *,
    spacing_ms=100.0,
    state_lag_ms=1.0,
    named=True,
    lose_action=(),
    lose_state=(),
    reset_at=None,
    forecast_from=None,
    forecast=None,
    repeats=2,
    extra=(),
):
    """What the recorder writes when the sim executes an action every ``spacing_ms``: executed
    action k, then ``state_lag_ms`` later (earlier when negative: the other subscription was
    served first) state k+1, stamped ``100 + k + 1`` s and republished ``repeats`` times before
    the next. ``named``: the actions name their states (this version's sim), else they carry
    only ``[segment, dx, dy]`` (bags recorded before). Actions in ``lose_action`` and states
    (every copy) in ``lose_state`` are missing; action ``reset_at`` is marked as a sim reset.
    ``extra``: more ``(time_ns, topic, bytes)`` messages."""
    spacing, lag = int(spacing_ms * MS), int(state_lag_ms * MS)
    t0 = 1000 * MS
    messages = [
        (t0 - (3 - i) * 100 * MS, "/rope/state", encode_pose_array(states[0], stamp=Stamp(100, 0))) for i in range(3)
    ]
    for k, action in enumerate(actions):
        t = t0 + k * spacing
        if forecast_from == k:
            messages.append((t - 2 * MS, "/rope/action", encode_action_plan(actions[k:])))
            messages.append((t - MS, "/rope/forecast", encode_forecast(forecast, stamp=Stamp(100 + k, 0))))
        if named:
            executed = encode_executed_action(action, Stamp(100 + k, 0), Stamp(101 + k, 0), reset=k == reset_at)
        else:
            executed = encode_action_plan(action[None])
        if k not in lose_action:
            messages.append((t, "/rope/executed_action", executed))
        if k + 1 not in lose_state:
            state = encode_pose_array(states[k + 1], stamp=Stamp(101 + k, 0))
            messages += [(t + lag + i * spacing // (repeats + 1), "/rope/state", state) for i in range(repeats + 1)]
    with BagWriter(path) as bag:
        for time_ns, topic, data in sorted([*messages, *extra], key=lambda m: m[0]):
            bag.write(topic, data, time_ns)


def assert_one_exact_run(pairs, trajectory):
    assert pairs.dropped == 0 and pairs.resets == 0 and len(pairs.runs) == 1, pairs.report
    states, actions, stamps = pairs.runs[0]
    assert np.array_equal(states, trajectory.states) and np.array_equal(actions, trajectory.actions)
    assert stamps == [Stamp(100 + k, 0) for k in range(len(states))]


def test_recorded_bag_opens_with_rosbags_and_pairs_back_exactly(trajectory, tmp_path):
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions)
    with AnyReader([tmp_path / "bag"]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/rope/state"] == 3 + 3 * 40 and counts["/rope/executed_action"] == 40
    assert_one_exact_run(pair_transitions(read_rope_bag(tmp_path / "bag")), trajectory)


# actions 1-5 ms apart (one action of a short rope takes 1.8-3.7 ms); the state of an action
# delivered before or after it, by up to more than the spacing (then after the next action)
FAST = [
    (1.0, 0.5),
    (1.0, -0.5),
    (1.8, 1.5),
    (1.8, -1.5),
    (2.0, 3.0),
    (2.0, -3.0),
    (3.7, 0.1),
    (3.7, -0.1),
    (5.0, 4.9),
    (5.0, -4.9),
]


@pytest.mark.parametrize("named", [True, False], ids=["named", "unnamed"])
@pytest.mark.parametrize(("spacing_ms", "state_lag_ms"), FAST)
def test_actions_milliseconds_apart_pair_exactly_in_either_delivery_order(
    trajectory, tmp_path, named, spacing_ms, state_lag_ms
):
    write_recording(
        tmp_path / "bag",
        trajectory.states,
        trajectory.actions,
        spacing_ms=spacing_ms,
        state_lag_ms=state_lag_ms,
        named=named,
    )
    bag = read_rope_bag(tmp_path / "bag")
    pairs = pair_transitions(bag)
    assert_one_exact_run(pairs, trajectory)
    history = ObservationHistory(len(trajectory.states))  # online, the same rule
    for _, kind, item in sorted(
        [(t, 0, (p, s)) for t, s, p in bag.states] + [(t, 1, a) for t, a in bag.executed], key=lambda m: m[:2]
    ):
        assert (history.add_state(*item) if kind == 0 else history.add_action(item)) == []
    window = history.window()
    assert np.array_equal(window.states, trajectory.states) and np.array_equal(window.actions, trajectory.actions)


@pytest.mark.parametrize("named", [True, False], ids=["named", "unnamed"])
@pytest.mark.parametrize("state_lag_ms", [1.5, -1.5])
def test_a_lost_action_cuts_the_run_and_is_never_mispaired(trajectory, tmp_path, named, state_lag_ms):
    write_recording(
        tmp_path / "bag",
        trajectory.states,
        trajectory.actions,
        spacing_ms=2.0,
        state_lag_ms=state_lag_ms,
        named=named,
        lose_action={10},
    )
    pairs = pair_transitions(read_rope_bag(tmp_path / "bag"))
    assert pairs.dropped == 1 and [len(a) for _, a, _ in pairs.runs] == [10, 29]
    assert np.array_equal(pairs.runs[1][0], trajectory.states[11:])
    assert np.array_equal(pairs.runs[1][1], trajectory.actions[11:])
    assert any("no executed action explains this change" in line for line in pairs.report)


@pytest.mark.parametrize("state_lag_ms", [1.5, -1.5])
def test_a_lost_state_drops_both_actions_around_it(trajectory, tmp_path, state_lag_ms):
    write_recording(
        tmp_path / "bag",
        trajectory.states,
        trajectory.actions,
        spacing_ms=2.0,
        state_lag_ms=state_lag_ms,
        lose_state={11},
    )
    pairs = pair_transitions(read_rope_bag(tmp_path / "bag"))
    assert pairs.dropped == 2 and [len(a) for _, a, _ in pairs.runs] == [10, 28]
    assert np.array_equal(pairs.runs[1][0], trajectory.states[12:]) and np.array_equal(
        pairs.runs[1][1], trajectory.actions[12:]
    )


def test_a_sim_reset_cuts_the_run_and_is_no_transition(trajectory, tmp_path):
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions, spacing_ms=2.0, reset_at=15)
    pairs = pair_transitions(read_rope_bag(tmp_path / "bag"))
    assert pairs.resets == 1 and pairs.dropped == 0 and [len(a) for _, a, _ in pairs.runs] == [15, 24]
    assert np.array_equal(pairs.runs[1][0], trajectory.states[16:]) and np.array_equal(
        pairs.runs[0][1], trajectory.actions[:15]
    )
    assert any("sim reset after the unstable action" in line for line in pairs.report)


@pytest.mark.slow
def test_bag2data_writes_a_dataset_that_trains(trajectory, tmp_path):
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions)
    manifest = bags_to_dataset([tmp_path / "bag"], tmp_path / "data", actions_per_trajectory=12)
    assert manifest["replay"]["trajectories"] == 3 and manifest["rope"] == {"n_segments": 10, "link_length_m": 0.01}
    assert json.loads((tmp_path / "data" / "manifest.json").read_text()) == manifest and "scene" not in manifest["spec"]
    dataset = load_dataset(tmp_path / "data")
    assert np.array_equal(dataset.states[1], trajectory.states[12:25]) and np.array_equal(
        dataset.actions[2], trajectory.actions[24:36]
    )
    record = train(
        tmp_path / "data",
        tmp_path / "run",
        TrainConfig(model="rssm-tiny", epochs=2, batch_size=2, window=8, pred_horizon=4),
    )
    assert record["epoch"] == 2 and np.isfinite(record["best_val"])
    with pytest.raises(ValueError, match="no run of 50 consecutive transitions"):
        bags_to_dataset([tmp_path / "bag"], tmp_path / "data50", actions_per_trajectory=50)


def test_score_bag_compares_a_forecast_with_what_followed(trajectory, tmp_path, capsys):
    forecast = trajectory.states[21:31].astype(np.float64).copy()
    forecast[:, :, 0] += 0.002  # 2 mm off everywhere
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions, forecast_from=20, forecast=forecast)
    assert main(["score-bag", str(tmp_path / "bag"), "--out", str(tmp_path / "score")]) == 0
    assert "1 of 1 forecasts scored" in capsys.readouterr().out
    result = json.loads((tmp_path / "score" / "score.json").read_text())
    assert np.allclose(result["rmse_mm_mean"], 2.0, atol=1e-3) and len(result["rmse_mm_mean"]) == 10
    assert result["topology_accuracy"] == [1.0] * 10
    assert (tmp_path / "score" / "rmse_per_step.png").is_file()


def test_score_bag_stops_a_forecast_at_a_sim_reset(trajectory, tmp_path):
    forecast = trajectory.states[21:31].astype(np.float64) + [0.002, 0.0, 0.0]
    write_recording(
        tmp_path / "bag", trajectory.states, trajectory.actions, forecast_from=20, forecast=forecast, reset_at=24
    )
    result = score_bag(tmp_path / "bag", tmp_path / "score")
    assert (
        result["resets"] == 1 and result["scored_per_step"] == [1] * 4 + [0] * 6
    )  # states 21..24, then the reset rope
    assert np.allclose(result["rmse_mm_mean"][:4], 2.0, atol=1e-3)
    assert any("only 4 of its 10 steps" in note for note in result["notes"])


def test_score_bag_scores_each_forecast_over_the_steps_its_own_plan_ran(trajectory, tmp_path):
    states, actions = trajectory.states.astype(np.float64), trajectory.actions.astype(np.float64)
    other = actions.copy()
    other[:, 1:] *= -1.0  # the opposite moves: a plan that did not run
    preempted = np.concatenate([actions[5:7], other[7:10]])  # its first 2 rows ran, then others did
    cases = {  # start step -> (plan rows, forecast steps)
        20: (actions[20:30], 10),
        5: (preempted, 5),
        10: (other[10:15], 5),
    }
    extra = []
    for k, (rows, steps) in cases.items():
        t = 1000 * MS + k * 100 * MS
        extra.append((t - 3 * MS, "/rope/forecast/plan", encode_plan_record(rows, f"p{k}", Stamp(100 + k, 0))))
        forecast = states[k + 1 : k + 1 + steps] + [0.002, 0.0, 0.0]
        extra.append((t - 2 * MS, "/rope/forecast", encode_forecast(forecast, stamp=Stamp(100 + k, 0))))
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions, extra=extra)
    result = score_bag(tmp_path / "bag", tmp_path / "score")
    assert result["forecasts"] == 3 and result["scored"] == 2
    assert result["not_scored_plan_did_not_run"] == 1 and result["scored_preempted"] == 1
    assert result["scored_unverified"] == 0
    assert result["scored_per_step"] == [2, 2] + [1] * 8  # p20 over 10 steps, p5 over the 2 that ran
    assert np.allclose(result["rmse_mm_mean"], 2.0, atol=1e-3)
    notes = "\n".join(result["notes"])
    assert "plan p10 did not run from its start state" in notes and "plan p5 ran 2 of its 5 steps" in notes


def test_bad_bags_give_one_line_or_read_as_far_as_they_go(trajectory, tmp_path, capsys):
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions, repeats=120)  # ~3 MB: several 1 MB chunks
    (tmp_path / "notabag").mkdir()
    (tmp_path / "notabag" / "x.mcap").write_bytes(b"hello, not an mcap file")
    with BagWriter(tmp_path / "states_only", {"/rope/state": "geometry_msgs/msg/PoseArray"}) as bag:
        bag.write("/rope/state", encode_pose_array(trajectory.states[0]), 1)
    cut = tmp_path / "killed"
    cut.mkdir()
    mcap = next((tmp_path / "bag").glob("*.mcap"))
    shutil.copy(mcap, cut / mcap.name)
    data = (cut / mcap.name).read_bytes()
    (cut / mcap.name).write_bytes(data[: int(len(data) * 0.6)])  # recorder killed: no summary, no footer

    killed = read_rope_bag(cut)
    assert killed.warnings and "data ends early" in killed.warnings[0]
    assert 0 < len(killed.states) < 3 + 121 * 40
    cases = {
        str(tmp_path / "missing"): "does not exist",
        str(tmp_path / "notabag"): "is not an MCAP file",
        str(tmp_path / "states_only"): "lacks the topic(s) /rope/executed_action",
    }
    for path, message in cases.items():
        assert main(["bag2data", path, "--out", str(tmp_path / "out")]) == 1
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
    assert main(["bag2data", str(cut), "--out", str(tmp_path / "from_killed"), "--actions-per-trajectory", "5"]) == 0
    assert "data ends early" in capsys.readouterr().out


def test_a_bag_killed_between_flushes_opens_even_after_a_full_chunk(trajectory, tmp_path):
    """rosbags closes a chunk by itself at 1 MiB; the provisional end must follow it there too."""
    writer = BagWriter(tmp_path / "bag")
    state = encode_pose_array(trajectory.states[0])
    for k in range(4000):  # ~3.5 MB: three chunks close between the flushes below
        writer.write("/rope/state", state, 1000 + k)
        if k == 10:
            writer.flush()
    killed = tmp_path / "killed"
    shutil.copytree(tmp_path / "bag", killed)  # the files as a kill -9 now would leave them
    writer.close()
    with AnyReader([killed]) as reader:
        stored = sum(1 for _ in reader.messages())
    assert 11 < stored < 4000  # beyond the last flush: everything in the chunks closed since
    assert len(read_rope_bag(killed).states) == stored


def write_tracker_recording(path, truth, extra=()) -> None:
    """What the recorder writes from a robot's tracker and controller: each settled rope of
    ``truth`` as 3 frames of 36 points with 2 mm of noise, stamped ``100 + k`` s plus 0, 30 and
    60 ms, 30 ms apart, then its bare executed action; ``extra``: more ``(time_ns, topic, bytes)``."""
    from ropedreamer_core.evaluation.perception_pairing import tracker_frame

    rng = np.random.default_rng(5)
    t, messages = 1000 * MS, list(extra)
    for k, rope in enumerate(truth.states):
        if k:
            messages.append((t, "/rope/executed_action", encode_action_plan(truth.actions[k - 1][None])))
        for frame in range(3):
            t += 30 * MS
            points = tracker_frame(rope.astype(np.float64), 36, 0.002, rng)
            messages.append((t, "/rope/state", encode_pose_array(points, stamp=Stamp(100 + k, 30 * frame * MS))))
        t += 100 * MS
    with BagWriter(path) as bag:
        for time_ns, topic, data in sorted(messages, key=lambda m: m[0]):
            bag.write(topic, data, time_ns)


def test_bag2data_makes_a_trackers_ropes_the_models_through_the_perception_front_end(short_trajectory, tmp_path):
    """36 noisy points (2 mm) per frame, 3 frames per settled rope, bare actions: the ropes of the
    model's 70 points, every action paired once, close to the simulated ropes."""
    _, truth = short_trajectory
    write_tracker_recording(tmp_path / "bag", truth)
    manifest = bags_to_dataset([tmp_path / "bag"], tmp_path / "data", actions_per_trajectory=15, rope_points=70)
    assert manifest["replay"]["trajectories"] == 1 and manifest["replay"]["dropped_transitions"] == 0
    assert manifest["spec"]["perceived"] == {"rope_points": 70, "link_length_m": 0.01}
    data = load_dataset(tmp_path / "data")
    assert data.states.shape == (1, 16, 70, 3) and np.array_equal(data.actions[0], truth.actions)
    error_mm = 1e3 * np.sqrt(((data.states[0] - truth.states) ** 2).sum(-1).mean(-1))
    assert error_mm.mean() < 2.4 and error_mm.max() < 4.0, error_mm  # measured 2.0 and 3.0 mm (2.6 and 4.2 before GCV)
    links = np.linalg.norm(np.diff(data.states[0], axis=1), axis=-1)
    assert np.allclose(links, 0.01, atol=1e-6)


def test_score_bag_scores_forecasts_from_a_trackers_ropes_against_the_ropes_the_front_end_made(
    short_trajectory, tmp_path, capsys
):
    """The predictor stamps a forecast with the newest frame of its start rope, a later frame
    than the one the rope became a state with; ``--rope-points`` scores it all the same."""
    from ropedreamer_core.perception import RopeInput

    _, truth = short_trajectory
    write_tracker_recording(tmp_path / "plain", truth)
    perceived = pair_transitions(read_rope_bag(tmp_path / "plain"), RopeInput(70, 0.01)).runs[0][0]
    forecast = perceived[6:16] + [0.002, 0.0, 0.0]  # 2 mm off the front end's ropes 6-15
    newest = Stamp(105, 60 * MS)  # the third frame of rope 5: a refresh of its state
    plan = (2050 * MS, "/rope/forecast", encode_forecast(forecast, stamp=newest))
    write_tracker_recording(tmp_path / "bag", truth, extra=[plan])
    assert main(["score-bag", str(tmp_path / "bag"), "--rope-points", "70", "--out", str(tmp_path / "score")]) == 0
    assert "1 of 1 forecasts scored" in capsys.readouterr().out
    result = json.loads((tmp_path / "score" / "score.json").read_text())
    assert np.allclose(result["rmse_mm_mean"], 2.0, atol=1e-6) and len(result["rmse_mm_mean"]) == 10
    assert result["dropped_transitions"] == 0


def test_score_bag_measures_how_often_the_truth_falls_inside_a_recorded_spread(trajectory, tmp_path, capsys):
    states, actions = trajectory.states.astype(np.float64), trajectory.actions.astype(np.float64)
    n_points = states.shape[1]
    extra = []
    for k in (10, 20):
        t = 1000 * MS + k * 100 * MS
        forecast = states[k + 1 : k + 6] + [0.002, 0.0, 0.0]  # every point 2 mm off the truth
        radius = np.full((5, n_points), 0.003)
        radius[:, : n_points // 4] = 0.001  # a quarter of the points too tight for a 2 mm error
        if k == 20:
            radius[2:] = 0.0  # from step 3 on nothing inside
        extra.append(
            (t - 3 * MS, "/rope/forecast/plan", encode_plan_record(actions[k : k + 5], f"p{k}", Stamp(100 + k, 0)))
        )
        extra.append((t - 2 * MS, "/rope/forecast", encode_forecast(forecast, stamp=Stamp(100 + k, 0))))
        extra.append((t - MS, "/rope/forecast/spread", encode_spread(radius, f"p{k}", Stamp(100 + k, 0))))
    write_recording(tmp_path / "bag", trajectory.states, trajectory.actions, extra=extra)
    assert main(["score-bag", str(tmp_path / "bag"), "--out", str(tmp_path / "score")]) == 0
    result = json.loads((tmp_path / "score" / "score.json").read_text())
    assert result["scored"] == 2 and result["spread_scored"] == 2
    inside = 1 - (n_points // 4) / n_points
    np.testing.assert_allclose(
        result["spread_coverage_90"], [inside, inside, inside / 2, inside / 2, inside / 2], atol=1e-4
    )
    assert "| inside the 90% spread |" in capsys.readouterr().out
