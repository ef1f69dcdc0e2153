"""``ropedreamer learning-curve``: one model trained on growing shares of the training split."""

from __future__ import annotations

import argparse

from ropedreamer_core.commands.common import positive_int
from ropedreamer_core.models.registry import MODEL_NAMES


def _size_and_checkpoint(text: str) -> tuple[int, str]:
    """``N=PATH`` -> ``(N, PATH)``."""
    size, sep, path = text.partition("=")
    if not sep or not path:
        raise argparse.ArgumentTypeError(f"expected N=CHECKPOINT, got {text!r}")
    return positive_int(size), path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "learning-curve", help="one model trained on growing shares of the training split, evaluated and fitted"
    )
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--out", required=True, help="output directory (re-run the same command to resume)")
    p.add_argument(
        "--sizes", type=positive_int, nargs="+", default=[50, 100, 200, 480], help="training trajectories per point"
    )
    p.add_argument("--model", default="rssm-res-s", choices=MODEL_NAMES, metavar="MODEL")
    p.add_argument("--preset", choices=("paper", "fit"), default="fit", help="training recipe (default fit)")
    p.add_argument("--minutes", type=float, default=0.0, help="wall-clock budget per point [min] (default 0: none)")
    p.add_argument("--epochs", type=positive_int, default=200, help="epoch cap per point (default 200)")
    p.add_argument("--rollouts", type=positive_int, default=500, help="at most this many test rollouts (default 500)")
    p.add_argument(
        "--extrapolate-to",
        type=positive_int,
        default=8000,
        help="extrapolate the fit to this many trajectories (default 8000, the paper's)",
    )
    p.add_argument(
        "--reuse",
        type=_size_and_checkpoint,
        nargs="+",
        default=[],
        metavar="N=CKPT",
        help="a finished run of the same recipe and data standing for size N (e.g. 480=runs/res_s_ds600/best.pt)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.pipelines.learning_curve import curve_table, run_learning_curve

    record = run_learning_curve(
        args.data,
        args.out,
        tuple(args.sizes),
        model=args.model,
        preset=args.preset,
        minutes=args.minutes,
        epochs=args.epochs,
        rollouts=args.rollouts,
        extrapolate_to=args.extrapolate_to,
        reuse=dict(args.reuse),
    )
    print(curve_table(record), end="")
    print(f"curve.json, curve.md and learning_curve.png in {args.out}")
