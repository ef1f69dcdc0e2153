"""``ropedreamer plan-eval``: MPC with a checkpoint against model-free controllers, closed loop in the sim."""

from __future__ import annotations

import argparse
import dataclasses

from ropedreamer_core.commands.common import positive_int
from ropedreamer_core.planning.cem import PlannerConfig
from ropedreamer_core.progress import progress_bar
from ropedreamer_core.settings import add_arguments, build, given

SETTINGS = ("samples", "horizon", "iterations", "time_budget_s", "spread_samples")
"""The CEM settings a run takes; its ``--seed`` seeds the episodes and the sampling."""


def add_parser(sub) -> None:
    p = sub.add_parser("plan-eval", help="MPC with a checkpoint against model-free controllers, closed loop in the sim")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--checkpoints", nargs="*", help="models to plan with (default: the shipped checkpoint)")
    p.add_argument("--ks", type=positive_int, nargs="+", default=[5, 10, 20], help="goal distances K [actions]")
    p.add_argument("--episodes", type=positive_int, default=30, help="episodes per K (default 30)")
    add_arguments(p, PlannerConfig, only=SETTINGS)
    p.add_argument(
        "--spread-weights",
        type=float,
        nargs="+",
        default=[],
        help="also plan with each of these risk weights λ [per m of forecast spread], beside the plain cost "
        "(models with a prior; docs/planning.md)",
    )
    p.add_argument("--threads", type=positive_int, default=2, help="torch threads (default 2)")
    p.add_argument("--seed", type=int, default=0, help="episode and sampling seed (default 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    import torch

    from ropedreamer_core.models.checkpoint import load_checkpoint
    from ropedreamer_core.planning.cem import CEMPlanner
    from ropedreamer_core.planning.evaluation import markdown_table, plan_eval
    from ropedreamer_core.planning.policies import MPC, Greedy, HoldLastState, Oracle, RandomActions
    from ropedreamer_core.pretrained import default_checkpoint
    from ropedreamer_core.sim.scene import RopeSceneConfig

    torch.set_num_threads(args.threads)
    config = build(PlannerConfig, {**given(args, PlannerConfig, only=SETTINGS), "seed": args.seed})
    scene = RopeSceneConfig()  # the rope the episodes are simulated with
    controllers: dict[str, object] = {}
    for path in args.checkpoints or [str(default_checkpoint())]:
        checkpoint = load_checkpoint(path)
        checkpoint.check_rope(scene.n_segments, scene.link_length_m)
        forecaster = checkpoint.forecaster("fast")
        controllers[f"MPC, {checkpoint.name}"] = MPC(CEMPlanner(forecaster, config))
        for weight in args.spread_weights:
            if not forecaster.samples:
                raise ValueError(f"--spread-weights: {checkpoint.name} has no prior to sample a spread from")
            risky = dataclasses.replace(config, spread_weight=weight)
            controllers[f"MPC, {checkpoint.name}, spread weight {weight:g}"] = MPC(CEMPlanner(forecaster, risky))
    controllers["MPC, no-change model"] = MPC(CEMPlanner(HoldLastState(), config))
    controllers["greedy (model-free)"] = Greedy()
    controllers["random actions"] = RandomActions(args.seed)
    controllers["oracle (the goal's actions)"] = Oracle()
    report = plan_eval(
        controllers,
        args.ks,
        args.episodes,
        args.out,
        seed=args.seed,
        progress=progress_bar("plan-eval", "run"),
        scene=scene,
    )
    print("\n".join(markdown_table(report)))
    print(f"plan_eval.json, plan_eval.md and plan_eval.png in {args.out}")
