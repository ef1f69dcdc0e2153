"""Plant one-line bugs in a copy of the tree and check that the tests named for each one fail.

    python tools/plant_bugs.py [--only NAME ...] [--list]     (make plant-bugs)

The tree (tracked and untracked files, not .git, .venv or build outputs) is copied once into a
temporary directory; each bug replaces one line there, runs its tests with ``PYTHONPATH`` set to
the copy (the ROS tests build the copy's colcon workspace) and restores the line. A bug whose
tests all pass *survived*: the suite cannot see it. Bugs marked ``equivalent`` change no
behaviour (the reason is given) and are expected to survive. Exit status 1 if any other bug
survived. Not part of CI: it runs the named tests once per bug (docs/development.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SKIP = {".git", ".venv", "build", "install", "log", "runs", "data", ".pytest_cache", "__pycache__"}
SKIP |= {"demo_out", "demo_offline", "perception_eval_out"}


@dataclasses.dataclass(frozen=True)
class Bug:
    name: str
    path: str
    line: str
    """The exact text to replace (it must occur once in the file)."""
    planted: str
    tests: tuple[str, ...]
    equivalent: str = ""
    """Why the planted line behaves exactly as the original (then it is expected to survive)."""


BUGS = (
    Bug(
        "pairing: accept a named action whatever state it started from",
        "ropedreamer_core/pairing.py",
        "if executed.source in self._stamps:",
        "if True:",
        ("tests/test_bags.py",),
    ),
    Bug(
        "pairing: pair unnamed actions by arrival order alone, no held-point check",
        "ropedreamer_core/pairing.py",
        "(a for a in unnamed if held_point_miss_m(self._last, positions, a.action) <= tolerance),",
        "iter(unnamed),",
        ("tests/test_bags.py", "tests/test_plans_history.py"),
    ),
    Bug(
        "pairing: a reset is taken as a transition",
        "ropedreamer_core/pairing.py",
        "if executed.reset:",
        "if False:",
        ("tests/test_bags.py", "tests/test_plans_history.py"),
    ),
    Bug(
        "sim: a reset is not marked",
        "ropedreamer_ros/ropedreamer_ros/sim_node.py",
        "reset = True",
        "reset = False",
        ("tests/ros/test_nodes.py::test_a_sim_reset_is_marked_and_cuts_the_run_online_and_in_the_bag",),
    ),
    Bug(
        "checkpoint: load with weights_only=False",
        "ropedreamer_core/models/checkpoint.py",
        "weights_only=True)",
        "weights_only=False)",
        ("tests/test_training.py", "tests/test_models_contract.py"),
    ),
    Bug(
        "rssm: targets one step late",
        "ropedreamer_core/models/rssm.py",
        "target = torch.stack([targets[:, t + 1 : t + 1 + c.pred_horizon] for t in starts], dim=1).flatten(0, 1)",
        "target = torch.stack([targets[:, t + 2 : t + 2 + c.pred_horizon] for t in starts], dim=1).flatten(0, 1)",
        ("tests/test_rssm.py", "tests/test_models_contract.py"),
    ),
    Bug(
        "rssm: the clean targets of noise augmentation ignored",
        "ropedreamer_core/models/rssm.py",
        "targets = states if targets is None else targets",
        "targets = states",
        ("tests/test_rssm.py",),
    ),
    Bug(
        "one-step models: targets one step late",
        "ropedreamer_core/models/one_step.py",
        "target = torch.stack([states[:, t + 1 : t + 1 + c.pred_horizon] for t in starts], dim=1).flatten(0, 1)",
        "target = torch.stack([states[:, t + 2 : t + 2 + c.pred_horizon] for t in starts], dim=1).flatten(0, 1)",
        ("tests/test_models_contract.py",),
    ),
    Bug(
        "kinematics: link directions rounded to float32 in encode",
        "ropedreamer_core/kinematics.py",
        "directions = links / lengths.clamp_min(_EPS)",
        "directions = (links / lengths.clamp_min(_EPS)).float().to(links.dtype)",
        ("tests/test_kinematics.py",),
    ),
    Bug(
        "topology: adjacent segments compared too (k=1)",
        "ropedreamer_core/topology.py",
        "a, b = np.triu_indices(n_seg, k=2)",
        "a, b = np.triu_indices(n_seg, k=1)",
        ("tests/test_topology.py",),
        equivalent="adjacent segments meet only at their shared point, where t is exactly 1.0 (the same float "
        "expression as the denominator) and t < 1 is required for every segment but the last one",
    ),
    Bug(
        "topology: segments two apart skipped (k=3)",
        "ropedreamer_core/topology.py",
        "a, b = np.triu_indices(n_seg, k=2)",
        "a, b = np.triu_indices(n_seg, k=3)",
        ("tests/test_topology.py",),
    ),
    Bug(
        "score-bag: forecast step 1 compared with the state it started from",
        "ropedreamer_core/bags/replay.py",
        "return run_states[i + 1 :], run_actions[i:]",
        "return run_states[i:], run_actions[i:]",
        ("tests/test_sample_bag.py",),
    ),
    Bug(
        "evaluate: forecasts fed the next actions",
        "ropedreamer_core/evaluation/open_loop.py",
        "predicted.append(forecaster.forecast(latent, actions[t, future - 1]).cpu().numpy())",
        "predicted.append(forecaster.forecast(latent, actions[t, future]).cpu().numpy())",
        ("tests/test_report.py",),
    ),
    Bug(
        "evaluate: the no-change reference holds the wrong state",
        "ropedreamer_core/evaluation/report.py",
        "still = np.repeat(states[starts[:, 0], starts[:, 1] + WARMUP - 1][:, None], HORIZON, axis=1)",
        "still = np.repeat(states[starts[:, 0], starts[:, 1] + WARMUP - 2][:, None], HORIZON, axis=1)",
        ("tests/test_report.py",),
    ),
    Bug(
        "predictor: executed actions not checked",
        "ropedreamer_core/runtime/forecast_scheduler.py",
        "parse_action_plan(executed.action, self.n_points, self.max_step_m, dims)",
        "pass",
        ("tests/test_forecast_scheduler.py",),
    ),
    Bug(
        "predictor: a plan before any state is forecast",
        "ropedreamer_core/runtime/forecast_scheduler.py",
        "if not self.history.ready:\n"
        '            return [Note("warning", "got a plan before any rope state: no forecast")]',
        'if False:\n            return [Note("warning", "got a plan before any rope state: no forecast")]',
        ("tests/test_forecast_scheduler.py",),
    ),
    Bug(
        "perception: a numbering flip between frames is not undone",
        "ropedreamer_core/perception.py",
        "return (reversed_rope, True) if flipped < min(kept, new_rope_distance_m) else (rope, False)",
        "return rope, False",
        ("tests/test_perception.py", "tests/test_forecast_scheduler.py"),
    ),
    Bug(
        "perception: a rope far from the last one in both numberings is numbered as the nearer one",
        "ropedreamer_core/perception.py",
        "new_rope_m = NEW_ROPE_DISTANCE_M + self._moved_m",
        'new_rope_m = float("inf")',
        ("tests/test_perception.py",),
    ),
    Bug(
        "perception: a long executed action makes the next frame a new rope (its flip not undone)",
        "ropedreamer_core/perception.py",
        "self._moved_m += float(np.hypot(action[1], action[2]))",
        "pass",
        ("tests/test_forecast_scheduler.py", "tests/test_perception.py"),
    ),
    Bug(
        "denoise: the cross-validation picks the worst λ",
        "ropedreamer_core/denoise.py",
        "return lambdas[score.argmin(-1)]",
        "return lambdas[score.argmax(-1)]",
        ("tests/test_denoise.py",),
    ),
    Bug(
        "denoise: sparse tracker points smoothed 16 times too much",
        "ropedreamer_core/denoise.py",
        "smoothed[noisy] = _whittaker(ropes, gcv_lambdas(ropes)).to(points.dtype)",
        "smoothed[noisy] = _whittaker(ropes, 16 * gcv_lambdas(ropes)).to(points.dtype)",
        ("tests/test_perception.py",),
    ),
    Bug(
        "perception: the state of a settled rope is re-averaged at every frame (a change per frame)",
        "ropedreamer_core/perception.py",
        "if self._state is None and len(self._group) >= self.settle_frames:",
        "if len(self._group) >= self.settle_frames:",
        ("tests/test_forecast_scheduler.py", "tests/test_perception.py"),
    ),
    Bug(
        "sim: plans longer than max_step_m executed",
        "ropedreamer_ros/ropedreamer_ros/sim_node.py",
        "values, self.sim.scene.n_segments, self.max_step_m, dims, self.max_plan_actions, held",
        "values, self.sim.scene.n_segments, 1e9, dims, self.max_plan_actions, held",
        ("tests/ros/test_nodes.py::test_bad_input_is_logged_and_the_nodes_keep_serving",),
    ),
    Bug(
        "executor: a newer plan no longer preempts the running one",
        "ropedreamer_core/runtime/plan_executor.py",
        "self._stop_running(by_reset=False)",
        "pass",
        ("tests/test_plan_executor.py",),
    ),
    Bug(
        "executor: the plan queue holds one plan more than queue_depth",
        "ropedreamer_core/runtime/plan_executor.py",
        "elif len(self._waiting) >= self.queue_depth:",
        "elif len(self._waiting) > self.queue_depth:",
        ("tests/test_plan_executor.py",),
    ),
    Bug(
        "predictor: a newer plan no longer supersedes the queued forecast",
        "ropedreamer_core/runtime/forecast_scheduler.py",
        "self._queued = Forecast(identity, rows, arrived, *(start or self._newest))",
        "self._queued = self._queued or Forecast(identity, rows, arrived, *(start or self._newest))",
        ("tests/test_forecast_scheduler.py",),
    ),
    Bug(
        "predictor: the sim counts as busy only while plans wait, not while its plan has rows left",
        "ropedreamer_core/runtime/forecast_scheduler.py",
        "return bool(self._waiting) or (length is not None and row < length - 1)",
        "return bool(self._waiting)",
        ("tests/test_forecast_scheduler.py",),
    ),
    Bug(
        "planner: the stall timeout never fires on a clock tick",
        "ropedreamer_core/runtime/goal_keeper.py",
        '"""The clock: a plan that stalled is planned again even when no message arrives."""\n'
        "        return self._decide(now)",
        '"""The clock: a plan that stalled is planned again even when no message arrives."""\n        return []',
        ("tests/test_goal_keeper.py",),
    ),
    Bug(
        "planner: the goal tolerance [m] compared with the RMSE in mm",
        "ropedreamer_core/runtime/goal_keeper.py",
        "if error_mm <= 1e3 * self.goal_tolerance_m:",
        "if error_mm <= self.goal_tolerance_m:",
        ("tests/test_goal_keeper.py",),
    ),
    Bug(
        "topics: a latched topic no longer heard from plain (volatile) publishers",
        "ropedreamer_ros/ropedreamer_ros/topics.py",
        "node.create_subscription(msg_type, topic.name, once, plain, raw=raw),",
        "",
        ("tests/ros/test_planner.py::test_a_goal_from_a_plain_publisher_is_heard_and_reached",),
    ),
)


def copy_tree(destination: Path) -> None:
    """The working tree without version control, virtual environments and build outputs."""
    shutil.copytree(REPO, destination, symlinks=True, ignore=lambda _, names: [n for n in names if n in SKIP])


def run_bug(bug: Bug, tree: Path) -> tuple[bool, float, str]:
    """Plant ``bug`` in ``tree``, run its tests, restore the file: (some test failed, seconds, last line)."""
    path = tree / bug.path
    original = path.read_text()
    if original.count(bug.line) != 1:
        raise SystemExit(
            f"{bug.name}: {bug.path} holds {original.count(bug.line)} copies of the line to replace, not 1"
        )
    path.write_text(original.replace(bug.line, bug.planted))
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    start = time.monotonic()
    try:
        result = subprocess.run(
            [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *bug.tests],
            cwd=tree,
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
    finally:
        path.write_text(original)
    lines = result.stdout.strip().splitlines()
    return result.returncode != 0, time.monotonic() - start, lines[-1] if lines else result.stderr.strip()[-200:]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", default=[], help="run the bugs whose names contain one of these words")
    parser.add_argument("--list", action="store_true", help="list the bugs and exit")
    args = parser.parse_args()
    bugs = [b for b in BUGS if not args.only or any(word in b.name for word in args.only)]
    if args.list:
        for bug in bugs:
            print(f"{bug.name}  ({bug.path}; {' '.join(bug.tests)})")
        return 0
    survivors = []
    with tempfile.TemporaryDirectory(prefix="planted_") as tmp:
        tree = Path(tmp) / "tree"
        copy_tree(tree)
        for bug in bugs:
            caught, seconds, last = run_bug(bug, tree)
            verdict = (
                "caught"
                if caught
                else ("survived (equivalent: " + bug.equivalent + ")" if bug.equivalent else "SURVIVED")
            )
            print(f"{verdict:>8}  {bug.name}  [{seconds:.0f} s: {last}]", flush=True)
            if not caught and not bug.equivalent:
                survivors.append(bug.name)
    if survivors:
        print(f"{len(survivors)} planted bug(s) no test caught: {', '.join(survivors)}")
    return 1 if survivors else 0


if __name__ == "__main__":
    raise SystemExit(main())
