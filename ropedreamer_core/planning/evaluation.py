"""``ropedreamer plan-eval``: controllers moving the simulated rope to goal shapes, closed loop.

An episode (seeded): reset, grasp a random segment, 4 random warm-up actions (the observed
window of 5 states a forecaster needs), then K more random actions of the data's distribution
from that start; the rope they reach is the goal. Every controller starts from the same start
(the simulator's full physics state is restored), sees the same window, and may take up to 2 K
actions, choosing each one from the rope it observes after the last (:mod:`policies`).

Reported per K and controller: the final shape RMSE to the goal [mm] (mean and median), the share
of episodes within 20, 30 and 40 mm, the actions used, the wall time per decision (p50 / p90)
and the episodes where the physics failed. Also the start's RMSE to the goal (doing nothing).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from ropedreamer_core.evaluation.metrics import rmse_mm
from ropedreamer_core.evaluation.open_loop import WARMUP
from ropedreamer_core.sim import RopeSceneConfig, RopeSimulator
from ropedreamer_core.sim.protocol import sample_trajectory_plan
from ropedreamer_core.sim.simulator import SimulationUnstable

THRESHOLDS_MM = (20, 30, 40)


@dataclasses.dataclass
class Episode:
    """One episode's start window, goal and the actions that made it."""

    k: int
    start_state: np.ndarray  # RopeSimulator.physics_state()
    window_points: np.ndarray  # (5, L, 3) [m]
    window_actions: np.ndarray  # (4, 3)
    goal: np.ndarray  # (L, 3) [m]
    goal_actions: np.ndarray  # (K, 3)
    held: int


def make_episode(sim: RopeSimulator, k: int, seed: int) -> Episode:
    """A random episode with a K-action goal (module docstring)."""
    rng = np.random.default_rng(seed)
    for attempt in range(10):
        plan = sample_trajectory_plan(rng, sim.scene.n_segments, WARMUP - 1 + k)
        try:
            sim.reset()
            sim.grasp(plan.grasp_segment)
            points = [sim.points()]
            for segment, dx, dy in plan.actions[: WARMUP - 1]:
                sim.apply_action(int(segment), float(dx), float(dy))
                points.append(sim.points())
            start = sim.physics_state()
            for segment, dx, dy in plan.actions[WARMUP - 1 :]:
                sim.apply_action(int(segment), float(dx), float(dy))
        except SimulationUnstable:
            continue
        return Episode(
            k, start, np.array(points), plan.actions[: WARMUP - 1].copy(), sim.points(),
            plan.actions[WARMUP - 1 :].copy(), plan.grasp_segment,
        )  # fmt: skip
    raise RuntimeError(f"episode seed {seed}: the physics failed 10 times")


@dataclasses.dataclass
class Outcome:
    """One controller on one episode: final rope, its RMSE to the goal, actions, decision times."""

    final: np.ndarray
    rmse_mm: float
    actions: int
    decision_s: list[float]
    unstable: bool


def run_episode(sim: RopeSimulator, episode: Episode, controller) -> Outcome:
    """Close the loop: ``controller.act`` on the observed window until it stops or 2 K actions."""
    sim.set_physics_state(episode.start_state)
    points, actions = list(episode.window_points), list(episode.window_actions)
    controller.reset(episode.goal_actions)
    times, used, unstable = [], 0, False
    for _ in range(2 * episode.k):
        action, seconds = controller.act(
            np.array(points[-WARMUP:]), np.array(actions[-(WARMUP - 1) :]), episode.goal,
            episode.held, 2 * episode.k - used,
        )  # fmt: skip
        times.append(seconds)
        if action is None:
            break
        try:
            sim.apply_action(episode.held, float(action[1]), float(action[2]))
        except SimulationUnstable:
            unstable = True
            break
        used += 1
        points.append(sim.points())
        actions.append(np.array([episode.held, action[1], action[2]]))
    final = points[-1]
    return Outcome(final, float(rmse_mm(final, episode.goal)), used, times, unstable)


def summarise(outcomes: list[Outcome], starts_mm: list[float]) -> dict:
    """The report row of one controller at one K (module docstring)."""
    errors = np.array([o.rmse_mm for o in outcomes])
    times = np.array([t for o in outcomes for t in o.decision_s]) * 1e3
    row = {
        "episodes": len(outcomes),
        "final_rmse_mm_mean": float(errors.mean()),
        "final_rmse_mm_median": float(np.median(errors)),
        "start_rmse_mm_mean": float(np.mean(starts_mm)),
        "actions_mean": float(np.mean([o.actions for o in outcomes])),
        "decision_ms_p50": float(np.percentile(times, 50)) if len(times) else 0.0,
        "decision_ms_p90": float(np.percentile(times, 90)) if len(times) else 0.0,
        "unstable": int(sum(o.unstable for o in outcomes)),
    }
    for threshold in THRESHOLDS_MM:
        row[f"success_{threshold}mm"] = float((errors <= threshold).mean())
    return row


def plan_eval(
    controllers: Mapping[str, object],
    ks: list[int],
    episodes: int | Mapping[int, int],
    out: str | Path,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    figure_episodes: int = 3,
    scene: RopeSceneConfig | None = None,
) -> dict:
    """Run every controller on the same episodes for each K, simulated with ``scene`` (default:
    the paper's); write ``plan_eval.json``, ``plan_eval.md`` and ``plan_eval.png`` (start, goal and
    final ropes of a few K = ks[len//2] episodes) under ``out``; return the report."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    counts = {k: episodes if isinstance(episodes, int) else episodes[k] for k in ks}
    sim = RopeSimulator(scene)
    total, done = sum(counts.values()) * len(controllers), 0
    report: dict = {"ks": ks, "episodes": counts, "seed": seed, "rows": {}}
    shown: list[tuple[Episode, dict[str, np.ndarray]]] = []
    for k in ks:
        results: dict[str, list[Outcome]] = {name: [] for name in controllers}
        starts = []
        for index in range(counts[k]):
            episode = make_episode(sim, k, seed * 100_003 + 1000 * k + index)
            starts.append(float(rmse_mm(episode.window_points[-1], episode.goal)))
            finals = {}
            for name, controller in controllers.items():
                outcome = run_episode(sim, episode, controller)
                results[name].append(outcome)
                finals[name] = outcome.final
                done += 1
                if progress:
                    progress(done, total)
            if k == ks[len(ks) // 2] and len(shown) < figure_episodes:
                shown.append((episode, finals))
        report["rows"][k] = {name: summarise(outcomes, starts) for name, outcomes in results.items()}
    (out / "plan_eval.json").write_text(json.dumps(report, indent=1) + "\n")
    (out / "plan_eval.md").write_text("\n".join(markdown_table(report)) + "\n")
    if shown:
        plot_episodes(shown, out / "plan_eval.png")
    return report


def markdown_table(report: dict) -> list[str]:
    """One row per K and controller."""
    lines = [
        "| K | controller | episodes | final RMSE mm: mean | median | <= 20 mm | <= 30 mm | <= 40 mm | actions "
        "| decision ms p50 | p90 | unstable |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k, rows in report["rows"].items():
        first = next(iter(rows.values()))
        lines.append(
            f"| {k} | (start: no action) | {first['episodes']} | {first['start_rmse_mm_mean']:.1f} | | | | | 0 | | | |"
        )
        for name, r in rows.items():
            lines.append(
                f"| {k} | {name} | {r['episodes']} | {r['final_rmse_mm_mean']:.1f} | {r['final_rmse_mm_median']:.1f} "
                f"| {r['success_20mm']:.0%} | {r['success_30mm']:.0%} | {r['success_40mm']:.0%} "
                f"| {r['actions_mean']:.1f} | {r['decision_ms_p50']:.1f} | {r['decision_ms_p90']:.1f} "
                f"| {r['unstable']} |"
            )
    return lines


def plot_episodes(shown: list[tuple[Episode, dict[str, np.ndarray]]], path: Path) -> None:
    """One XY panel per episode: start (grey), goal (black) and each controller's final rope."""
    from ropedreamer_core.plots import _pyplot

    plt = _pyplot()
    colors = ["tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown"]
    fig, axes = plt.subplots(1, len(shown), figsize=(5.0 * len(shown), 4.6), squeeze=False)
    for ax, (episode, finals) in zip(axes[0], shown):
        start, goal = 1e3 * episode.window_points[-1], 1e3 * episode.goal
        ax.plot(start[:, 0], start[:, 1], "-", color="0.7", lw=3, label="start")
        ax.plot(goal[:, 0], goal[:, 1], "-", color="k", lw=2.5, label="goal")
        for (name, final), color in zip(finals.items(), colors):
            mm = 1e3 * final
            ax.plot(
                mm[:, 0], mm[:, 1], "-", color=color, lw=1.5, label=f"{name} ({rmse_mm(final, episode.goal):.0f} mm)"
            )
        ax.plot(*goal[episode.held, :2], "k*", ms=10)
        ax.set_title(f"K = {episode.k}, held segment {episode.held}", fontsize=10)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
