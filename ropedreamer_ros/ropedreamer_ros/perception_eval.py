"""``ros2 run ropedreamer_ros perception_eval``: the installed predictor fed as a robot feeds it, scored.

Starts the installed ``predictor`` (``--checkpoint``, default the shipped one; default
parameters, so ``rope_input`` ``auto``, with ``perception_frames`` at most ``--frames``) as its own
process, on loopback in the DDS domain ``--domain-id`` (default from the pid, not the ambient
``ROS_DOMAIN_ID``: a running robot there would hear the replayed ropes; the run stops when it
finds other nodes in its domain). From this process it replays the first ``--trajectories``
trajectories (default all) of a
dataset split, back to back, as a robot's tracker and controller would send them, with no sim:

- every settled rope as ``--frames`` frames on ``rope/state`` of ``--points`` points at equal arc
  lengths, each point with Gaussian noise of ``--sigma-mm`` per axis, numbered from the other end
  with chance ``--flip`` per settled rope (:func:`~ropedreamer_core.evaluation.perception_pairing.tracker_frames`);
- after it, the executed action on ``rope/executed_action``, bare (``[segment, dx, dy]``, no labels);
  nothing on ``rope/held_segment``;
- at each rollout start s of the evaluation protocol (5 warm-up ropes, the next ``--horizon``
  actions, starts ``--stride`` states apart: :func:`~ropedreamer_core.evaluation.open_loop.rollout_starts`),
  once the warm-up rope s + 4 is sent, the recorded actions from there as a plan on ``rope/action``;
  it waits up to ``--timeout-s`` for the forecast on ``rope/forecast``, which must carry the stamp
  of a frame of the newest rope sent (it starts from that rope; the plan may overtake the rope's
  last frame on the way, topics keep no order between them). A forecast from an older rope is
  counted, not scored.

Messages go out ``1 / --rate-hz`` apart. Each forecast is scored against the recorded ropes (RMSE
per step, :func:`ropedreamer_core.evaluation.metrics.rmse_mm`) beside the same checkpoint's
forecast in this process from the recorded ropes themselves, on the same rollouts (the clean
reference of ``ropedreamer pairing-eval``). The perception-input goal: every plan gets a forecast,
within 1.25 x + 2 mm of the clean one at t = 10 and t = 50. Writes ``perception_eval.json``,
``perception_eval.md``, ``rmse_per_step.png`` and the predictor's log to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np

from ropedreamer_core import interfaces
from ropedreamer_ros.processes import start_installed_node, stop_nodes
from ropedreamer_ros.readiness import wait_until_ready

GOAL_FACTOR, GOAL_MARGIN_MM, GOAL_STEPS = 1.25, 2.0, (10, 50)
"""Forecasts from a tracker's ropes within GOAL_FACTOR x the clean RMSE + GOAL_MARGIN_MM at these steps."""
STAMPS_PER_TRAJECTORY = 1000
"""Frame stamps: ``1 + 1000 k + t`` seconds for state t of trajectory k, the frame in nanoseconds."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from ropedreamer_core.evaluation.open_loop import HORIZON, ROLLOUT_STRIDE, WARMUP

    parser = argparse.ArgumentParser(prog="perception_eval", description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="dataset directory (ropedreamer generate or bag2data)")
    parser.add_argument("--split", default="test", help="train, val, test or all (default test)")
    parser.add_argument("--trajectories", type=int, default=0, help="first trajectories of the split (default 0: all)")
    parser.add_argument("--checkpoint", help="checkpoint for the predictor (default: the shipped one)")
    parser.add_argument("--points", type=int, default=36, help="points per tracker frame (default 36)")
    parser.add_argument("--sigma-mm", type=float, default=2.0, help="noise per axis on every point [mm] (default 2)")
    parser.add_argument("--frames", type=int, default=3, help="frames per settled rope (default 3)")
    parser.add_argument("--flip", type=float, default=0.1, help="chance a settled rope is numbered from its far end")
    parser.add_argument("--horizon", type=int, default=HORIZON, help=f"planned actions per rollout (default {HORIZON})")
    parser.add_argument("--warmup", type=int, default=WARMUP, help=f"warm-up ropes per rollout (default {WARMUP})")
    parser.add_argument(
        "--stride", type=int, default=ROLLOUT_STRIDE, help=f"states between rollout starts (default {ROLLOUT_STRIDE})"
    )
    parser.add_argument("--rate-hz", type=float, default=100.0, help="messages per second (default 100)")
    parser.add_argument("--timeout-s", type=float, default=10.0, help="wait for each forecast (default 10 s)")
    parser.add_argument("--seed", type=int, default=0, help="noise and flips (default 0)")
    parser.add_argument(
        "--domain-id", type=int, default=30 + os.getpid() % 60, help="ROS_DOMAIN_ID of the run (default 30-89 by pid)"
    )
    parser.add_argument("--out", required=True, help="directory for the report")
    args = parser.parse_args(argv)
    if args.points < 2 or args.frames < 1 or args.trajectories < 0 or not args.rate_hz > 0:
        parser.error(
            "--points must be at least 2, --frames at least 1, --trajectories not negative, --rate-hz positive"
        )
    if not (0.0 <= args.flip <= 1.0) or args.sigma_mm < 0:
        parser.error("--flip must lie in [0, 1] and --sigma-mm must not be negative")
    if not 0 <= args.domain_id <= 232:
        parser.error("--domain-id must lie in 0-232 (Fast DDS's ports)")
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain_id))
    from ropedreamer_core.data.dataset import load_dataset
    from ropedreamer_core.evaluation.open_loop import rollout_starts
    from ropedreamer_core.models.checkpoint import load_checkpoint
    from ropedreamer_core.perception import SETTLE_FRAMES
    from ropedreamer_core.pretrained import default_checkpoint

    checkpoint = args.checkpoint or str(default_checkpoint())
    forecaster = load_checkpoint(checkpoint).forecaster("fast")
    dataset = load_dataset(args.data)
    states, actions = dataset.subset(args.split)
    count = args.trajectories or len(states)
    states, actions = states[:count].astype(float), actions[:count].astype(float)
    if states.shape[2] != forecaster.n_segments:
        raise SystemExit(
            f"perception_eval: {args.data} has ropes of {states.shape[2]} points, "
            f"{checkpoint} forecasts {forecaster.n_segments}"
        )
    if states.shape[1] > STAMPS_PER_TRAJECTORY:
        raise SystemExit(f"perception_eval: trajectories of over {STAMPS_PER_TRAJECTORY} states are not supported")
    try:
        rows = rollout_starts(len(states), states.shape[1], args.warmup, args.horizon, args.stride)
    except ValueError as error:
        raise SystemExit(f"perception_eval: {error}") from None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = {"checkpoint": checkpoint, "horizon": args.horizon, "warmup": args.warmup}
    params["perception_frames"] = min(args.frames, SETTLE_FRAMES)  # as pairing-eval sets it up
    predictor = start_installed_node("predictor", params, out / "predictor.log")
    try:
        over_ros, counts = _replay(args, states, actions, rows, predictor, out / "predictor.log")
    finally:
        stop_nodes({"predictor": (predictor, out / "predictor.log")})
    clean = _clean_forecasts(forecaster, states, actions, rows, args)
    _report(args, checkpoint, forecaster.description, rows, over_ros, clean, counts, out)


def _replay(
    args: argparse.Namespace,
    states: np.ndarray,
    actions: np.ndarray,
    rows: np.ndarray,
    predictor: subprocess.Popen,
    log: Path,
) -> tuple[list[np.ndarray | None], dict]:
    """Stream the trajectories to the predictor (module docstring).

    Returns the RMSE per step ``(H,)`` [mm] of each rollout's forecast (None: no forecast from
    the right rope in time) and the counts.
    """
    import rclpy
    from geometry_msgs.msg import PoseArray
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from ropedreamer_core.evaluation.metrics import rmse_mm
    from ropedreamer_core.evaluation.perception_pairing import tracker_frames
    from ropedreamer_core.messages.codec import Stamp, decode_forecast, encode_action_plan, encode_pose_array
    from ropedreamer_ros.topics import qos_of

    rclpy.init()
    node = rclpy.create_node("ropedreamer_perception_eval")
    forecasts: dict[int, object] = {}  # by the rope each starts from (its frames' stamps' seconds)

    def on_forecast(data: bytes) -> None:
        forecast = decode_forecast(data)
        forecasts[forecast.stamp.sec] = forecast

    node.create_subscription(
        MultiDOFJointTrajectory, interfaces.FORECAST.name, on_forecast, qos_of(interfaces.FORECAST), raw=True
    )
    state_pub = node.create_publisher(PoseArray, interfaces.STATE.name, qos_of(interfaces.STATE))
    executed_pub = node.create_publisher(
        Float64MultiArray, interfaces.EXECUTED_ACTION.name, qos_of(interfaces.EXECUTED_ACTION)
    )
    plan_pub = node.create_publisher(Float64MultiArray, interfaces.ACTION.name, qos_of(interfaces.ACTION))
    counts = {"plans": 0, "forecasts": 0, "from_an_older_rope": 0, "missing": 0, "frames": 0, "flipped_ropes": 0}
    pause_s = 1.0 / args.rate_hz

    def send(publisher, data: bytes) -> None:
        publisher.publish(data)
        until = time.monotonic() + pause_s
        while time.monotonic() < until:
            rclpy.spin_once(node, timeout_sec=max(0.0, until - time.monotonic()))

    try:
        try:
            wait_until_ready(node, "rope_predictor", 120.0, process=predictor)
        except RuntimeError as error:
            raise SystemExit(f"perception_eval: the predictor did not start: {error} (see {log})") from None
        deadline = time.monotonic() + 30.0
        while (
            node.count_publishers(interfaces.FORECAST.name) < 1
            or min(p.get_subscription_count() for p in (state_pub, executed_pub, plan_pub)) < 1
        ):
            if time.monotonic() > deadline:
                raise SystemExit(f"perception_eval: the predictor's topics did not match within 30 s (see {log})")
            rclpy.spin_once(node, timeout_sec=0.05)
        others = {name for name, _ in node.get_node_names_and_namespaces()} - {node.get_name(), "rope_predictor"}
        if others:
            raise SystemExit(
                f"perception_eval: ROS domain {os.environ['ROS_DOMAIN_ID']} has other nodes "
                f"({', '.join(sorted(others))}), which would hear the replayed ropes: choose another --domain-id"
            )
        rng = np.random.default_rng(args.seed)
        errors: list[np.ndarray | None] = []
        for k in range(len(states)):
            starts = set(int(s) for s in rows[rows[:, 0] == k, 1])
            last = max(starts) + args.warmup - 1
            for t in range(last + 1):
                flip = t > 0 and rng.random() < args.flip
                counts["flipped_ropes"] += flip
                frames = tracker_frames(states[k, t], args.points, 1e-3 * args.sigma_mm, args.frames, flip, rng)
                rope = 1 + STAMPS_PER_TRAJECTORY * k + t
                for frame, points in enumerate(frames):
                    send(state_pub, encode_pose_array(points, stamp=Stamp(sec=rope, nanosec=frame)))
                    counts["frames"] += 1
                if t - args.warmup + 1 in starts:
                    plan = actions[k, t : t + args.horizon]
                    counts["plans"] += 1
                    forecasts.clear()  # a late answer to an earlier plan is not this one's
                    send(plan_pub, encode_action_plan(plan, label=f"plan k{k}s{t - args.warmup + 1}"))
                    until = time.monotonic() + args.timeout_s
                    while not forecasts and time.monotonic() < until:
                        if predictor.poll() is not None:
                            raise SystemExit(
                                f"perception_eval: the predictor exited ({predictor.returncode}; see {log})"
                            )
                        rclpy.spin_once(node, timeout_sec=0.05)
                    if rope in forecasts:
                        counts["forecasts"] += 1
                        truth = states[k, t + 1 : t + 1 + args.horizon]
                        errors.append(rmse_mm(forecasts[rope].positions, truth))
                    else:
                        counts["from_an_older_rope" if forecasts else "missing"] += 1
                        errors.append(None)
                if t < last:
                    send(executed_pub, encode_action_plan(actions[k, t][None]))  # bare [segment, dx, dy]
            done = f"{counts['forecasts']} of {counts['plans']} plans forecast"
            print(f"perception_eval: trajectory {k + 1}/{len(states)}, {done}", flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return errors, counts


def _clean_forecasts(forecaster, states: np.ndarray, actions: np.ndarray, rows: np.ndarray, args) -> np.ndarray:
    """``(R, H)`` RMSE [mm] of the same checkpoint's forecasts in process from the recorded ropes."""
    from ropedreamer_core.evaluation.perception_pairing import perceived_forecast_rmse_mm

    starts = tuple(int(s) for s in np.unique(rows[:, 1]))  # the same in every trajectory, trajectory-major
    return perceived_forecast_rmse_mm(
        forecaster, states, actions, states.shape[2], 0.0, 1, starts, 0, args.warmup, args.horizon
    )


def _report(
    args, checkpoint: str, description: str, rows, over_ros, clean: np.ndarray, counts: dict, out: Path
) -> None:
    from ropedreamer_core.plots import plot_rmse_per_step

    answered = np.array([e is not None for e in over_ros])
    ros = np.array([e for e in over_ros if e is not None]).reshape(-1, args.horizon)
    clean_answered = clean[answered]
    steps = [t for t in (1, 10, 50) if t <= args.horizon]
    goal_steps = [t for t in GOAL_STEPS if t <= args.horizon]
    mean_ros, mean_clean = ros.mean(0) if len(ros) else np.full(args.horizon, np.nan), clean_answered.mean(0)
    bound = GOAL_FACTOR * mean_clean + GOAL_MARGIN_MM
    within = bool(answered.all()) and all(mean_ros[t - 1] <= bound[t - 1] for t in goal_steps)
    result = {
        "settings": vars(args) | {"checkpoint": checkpoint},
        "counts": counts,
        "rollouts": len(rows),
        "rmse_mm": {"over_ros": mean_ros.tolist(), "clean_in_process": mean_clean.tolist()},
        "rollouts_rmse_mm": {  # per rollout [trajectory, start] that got a forecast
            "rows": rows[answered].tolist(),
            "over_ros": ros.tolist(),
            "clean_in_process": clean_answered.tolist(),
        },
        "goal": {"steps": goal_steps, "bound_mm": [float(bound[t - 1]) for t in goal_steps], "met": within},
    }
    (out / "perception_eval.json").write_text(json.dumps(result, indent=1) + "\n")
    plot_rmse_per_step(
        {"tracker over ROS": ros, "recorded ropes, in process": clean_answered},
        out / "rmse_per_step.png",
        f"{args.points} points, {args.sigma_mm:g} mm, {args.frames} frames per rope",
    )

    def cells(rmse: np.ndarray) -> str:
        return " | ".join(f"{rmse[t - 1]:.1f}" for t in steps)

    lines = [
        f"{len(rows)} rollouts of the first {len(np.unique(rows[:, 0]))} trajectories of {args.data} ({args.split}), "
        f"{checkpoint} ({description})",
        f"tracker: {args.points} points, {args.sigma_mm:g} mm per axis, {args.frames} frames per settled rope, "
        f"{counts['flipped_ropes']} ropes numbered from the far end, bare actions, {args.rate_hz:g} messages/s",
        "",
        f"plans {counts['plans']}, forecasts {counts['forecasts']}, from an older rope "
        f"{counts['from_an_older_rope']}, missing {counts['missing']}",
        "",
        "| warm-up ropes | rollouts | " + " | ".join(f"RMSE t={t} [mm]" for t in steps) + " |",
        "|---|---|" + "---|" * len(steps),
        f"| recorded, in process | {int(answered.sum())} | {cells(mean_clean)} |",
        f"| tracker, over ROS | {len(ros)} | {cells(mean_ros)} |",
        "",
        "goal (every plan forecast, at t = "
        + ", ".join(f"{t}: {mean_ros[t - 1]:.1f} <= {bound[t - 1]:.1f} mm" for t in goal_steps)
        + f"): {'met' if within else 'missed'}",
    ]
    text = "\n".join(lines) + "\n"
    (out / "perception_eval.md").write_text(text)
    print(text + f"perception_eval.json, perception_eval.md and rmse_per_step.png in {out}")


if __name__ == "__main__":
    main()
