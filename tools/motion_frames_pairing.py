"""A tracker that streams frames through the motion, not only of the settled rope: how the
perception front end and the pairing take it (docs/ros.md, "Limits").

The paper's scene runs ``--actions`` held actions; every ``--frame-ms`` of simulated time,
through the gripper's motion and the rope's settling, the tracker sends a frame of ``--points``
points with ``--sigma-mm`` of noise per axis. The controller reports each bare action when it is
commanded (``--report commanded``: before the frames of its motion) or once the rope settled
(``settled``: after them); ``--dwell F`` sends F more frames of the settled rope after each
action (a robot that waits before its next move). Printed: actions paired, paired with the wrong
action, states dropped, window restarts, and how far the paired states lie from the settled
ropes::

    .venv/bin/python tools/motion_frames_pairing.py --report settled --dwell 3
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

from ropedreamer_core.evaluation.perception_pairing import tracker_frame
from ropedreamer_core.messages.codec import ExecutedAction
from ropedreamer_core.pairing import Dropped, Pairing, Start, Step
from ropedreamer_core.perception import PERCEPTION_HELD_POINT_TOLERANCE_M, PerceptionFrontEnd
from ropedreamer_core.sim import RopeSimulator
from ropedreamer_core.sim import simulator as simulator_module
from ropedreamer_core.sim.protocol import sample_trajectory_plan


def stream(actions: int, frame_ms: float, report: str, dwell: int, seed: int) -> tuple[list, list, np.ndarray]:
    """``(messages, settled ropes, actions)``: messages ``("frame", rope (L, 3), action index)`` and
    ``("action", action (3,), index)`` in the order the robot sends them; ``settled[j]`` is the
    rope after action j."""
    sim = RopeSimulator()
    captured: list[np.ndarray] = []
    every = max(1, round(1e-3 * frame_ms / sim.model.opt.timestep))
    steps = [0]
    step = mujoco.mj_step

    def stepping(model, data, *args):  # the simulator's every physics step, with a frame now and then
        step(model, data, *args)
        steps[0] += 1
        if steps[0] % every == 0:
            captured.append(sim.points().copy())

    plan = sample_trajectory_plan(np.random.default_rng(seed), sim.scene.n_segments, actions)
    sim.grasp(plan.grasp_segment)
    messages, settled = [], []
    simulator_module.mujoco.mj_step = stepping
    try:
        for j, action in enumerate(plan.actions.astype(np.float64)):
            captured.clear()
            sim.apply_action(int(action[0]), float(action[1]), float(action[2]))
            settled.append(sim.points().copy())
            frames = [("frame", rope, j) for rope in captured]
            told = [("action", action, j)]
            messages += told + frames if report == "commanded" else frames + told
            messages += [("frame", settled[-1], j)] * dwell
    finally:
        simulator_module.mujoco.mj_step = step
    return messages, settled, plan.actions.astype(np.float64)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--actions", type=int, default=20, help="held actions (default 20)")
    parser.add_argument("--frame-ms", type=float, default=1000 / 30, help="simulated time between frames (30 Hz)")
    parser.add_argument("--report", choices=("commanded", "settled"), default="settled", help="when actions are sent")
    parser.add_argument("--dwell", type=int, default=0, help="frames of the settled rope after each action")
    parser.add_argument("--points", type=int, default=36, help="points per frame (default 36)")
    parser.add_argument("--sigma-mm", type=float, default=2.0, help="noise per axis [mm] (default 2)")
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    messages, settled, actions = stream(args.actions, args.frame_ms, args.report, args.dwell, args.seed)
    rng = np.random.default_rng(args.seed)
    front = PerceptionFrontEnd(settled[0].shape[0], 0.01)
    pairing = Pairing(PERCEPTION_HELD_POINT_TOLERANCE_M)
    events = []
    for kind, value, j in messages:
        if kind == "frame":
            made = front.add_frame(tracker_frame(value, args.points, 1e-3 * args.sigma_mm, rng), j)
            events += pairing.add_state(*made) if made else []
        else:
            front.action_executed(value)
            events += pairing.add_action(ExecutedAction(value))
    events += pairing.flush()
    steps = [e for e in events if isinstance(e, Step)]
    wrong = sum(not np.array_equal(e.action, actions[e.stamp]) for e in steps)  # stamp: the action it came in
    off = [1e3 * np.linalg.norm(e.positions - settled[e.stamp], axis=1).mean() for e in steps]
    frames = sum(kind == "frame" for kind, _, _ in messages)
    print(
        f"{frames} frames, {len(actions)} actions reported when {args.report}, dwell {args.dwell}: "
        f"{len(steps)} paired, {wrong} with the wrong action, "
        f"{sum(isinstance(e, Dropped) for e in events)} dropped, "
        f"{sum(isinstance(e, Start) for e in events) - 1} restarts; "
        f"paired states {np.mean(off):.1f} mm (at most {np.max(off):.1f}) from the settled ropes"
    )


if __name__ == "__main__":
    main()
