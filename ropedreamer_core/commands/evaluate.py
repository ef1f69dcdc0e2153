"""``ropedreamer evaluate``: open-loop forecasts of checkpoints on a dataset split, one report."""

from __future__ import annotations

import argparse
from pathlib import Path

from ropedreamer_core.commands.common import CliError, positive_int
from ropedreamer_core.progress import progress_bar


def add_parser(sub) -> None:
    p = sub.add_parser("evaluate", help="open-loop forecasts (5 warm-up, 50 steps) of checkpoints on a dataset split")
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument(
        "--checkpoints", nargs="+", help="checkpoint files (best.pt of each run; default: the shipped checkpoint)"
    )
    p.add_argument("--out", required=True, help="report directory")
    p.add_argument("--rollouts", type=positive_int, default=500, help="at most this many rollouts (default 500)")
    p.add_argument(
        "--physics",
        action="store_true",
        help="also re-simulate every rollout from its last observed state (a reference row; ~3 s per rollout)",
    )
    p.add_argument("--workers", type=positive_int, default=1, help="simulation processes for --physics (default 1)")
    p.add_argument(
        "--split",
        choices=("train", "val", "test", "all"),
        default="test",
        help="which trajectories (default test; all: every one, for a world the model never trained on)",
    )
    p.add_argument(
        "--reversed",
        action="store_true",
        help="number every rope from its other end first (do forecasts depend on which end is point 0?)",
    )
    p.add_argument(
        "--noise-mm",
        type=float,
        nargs="+",
        default=[],
        metavar="SIGMA",
        help="also forecast from warm-up ropes with Gaussian sensor noise of these σ per axis [mm], "
        "e.g. 1 2 5: a table of each noisy RMSE over the clean one",
    )
    p.add_argument(
        "--samples",
        type=positive_int,
        default=0,
        metavar="N",
        help="also draw N forecasts per rollout from each stochastic model's prior: coverage of their "
        "50%%/90%% radii, spread against error, a reliability figure (docs/uncertainty.md)",
    )
    p.add_argument(
        "--no-denoise",
        action="store_true",
        help="feed the models noisy ropes as they are, without the chain fit (to measure what it gains)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    if any(not sigma > 0 for sigma in args.noise_mm):
        raise CliError(f"--noise-mm levels must be positive, got {args.noise_mm}")
    from ropedreamer_core.evaluation.report import evaluate
    from ropedreamer_core.pretrained import default_checkpoint

    checkpoints = args.checkpoints or [str(default_checkpoint())]
    report = evaluate(
        args.data,
        checkpoints,
        args.out,
        max_rollouts=args.rollouts,
        split=args.split,
        progress=progress_bar("evaluate", "model"),
        physics=args.physics,
        workers=args.workers,
        physics_progress=progress_bar("physics", "rollout"),
        reversed_=args.reversed,
        noise_mm=tuple(args.noise_mm),
        denoise=not args.no_denoise,
        samples=args.samples,
    )
    if report["rollouts"] < args.rollouts:
        print(
            f"note: the {args.split} split holds {report['rollouts']} rollouts, "
            f"fewer than the {args.rollouts} asked for"
        )
    print((Path(args.out) / "report.md").read_text(), end="")
    print(f"report.json, report.md and figures in {args.out}")
