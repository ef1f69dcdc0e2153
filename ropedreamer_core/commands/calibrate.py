"""``ropedreamer calibrate``: fit the sampled forecasts' radii to a validation split."""

from __future__ import annotations

import argparse
from pathlib import Path

from ropedreamer_core.commands.common import CliError, positive_int


def add_parser(sub) -> None:
    p = sub.add_parser(
        "calibrate",
        help="scale a stochastic checkpoint's sampled-forecast radii so they cover their share on a validation split",
    )
    p.add_argument("--checkpoint", help="checkpoint to calibrate (default: the shipped one)")
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--split", default="val", help="the split fitted on (default val; never the test split)")
    p.add_argument("--out", required=True, help="the calibrated checkpoint to write (a copy with its calibration)")
    p.add_argument("--samples", type=positive_int, default=32, help="forecasts drawn per rollout (default 32)")
    p.add_argument("--rollouts", type=positive_int, default=300, help="at most this many rollouts (default 300)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.data.dataset import load_dataset
    from ropedreamer_core.evaluation.calibration import REPORTED_QUANTILES, REPORTED_STEPS, fit_calibration
    from ropedreamer_core.evaluation.open_loop import HORIZON, ROLLOUT_STRIDE, WARMUP, rollout_starts
    from ropedreamer_core.models.checkpoint import load_checkpoint, with_calibration
    from ropedreamer_core.pretrained import default_checkpoint

    if args.split == "test":
        raise CliError("calibrate on a validation split, not the test split the reports score")
    source = args.checkpoint or str(default_checkpoint())
    if Path(args.out).resolve() == Path(source).resolve():
        raise CliError("--out must not overwrite the checkpoint it calibrates")
    checkpoint = load_checkpoint(source)
    forecaster = checkpoint.forecaster()
    if not forecaster.samples:
        raise CliError(f"{source} holds {checkpoint.name}, which has no stochastic prior to sample")
    dataset = load_dataset(args.data)
    checkpoint.check_rope(dataset.n_segments, dataset.link_length_m)
    states, actions = dataset.subset(args.split)
    if len(states) == 0:
        raise CliError(f"{args.data} has no {args.split} trajectories")
    starts = rollout_starts(len(states), states.shape[1], WARMUP, HORIZON, ROLLOUT_STRIDE, limit=args.rollouts)
    calibration, shares = fit_calibration(forecaster, states, actions, starts, args.samples)
    with_calibration(source, args.out, calibration)
    print(f"{len(starts)} rollouts of the {args.split} split of {args.data}, {args.samples} samples each")
    print(
        "| coverage | "
        + " | ".join(f"{int(100 * q)}% t={s}" for q in REPORTED_QUANTILES for s in REPORTED_STEPS)
        + " |"
    )
    print("|---|" + "---|" * (len(REPORTED_QUANTILES) * len(REPORTED_STEPS)))
    for key in ("raw", "calibrated"):
        row = [shares[key][calibration.quantiles.index(q)][s - 1] for q in REPORTED_QUANTILES for s in REPORTED_STEPS]
        print(f"| {key} | " + " | ".join(f"{100 * c:.0f}%" for c in row) + " |")
    print(f"wrote {args.out}")
