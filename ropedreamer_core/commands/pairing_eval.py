"""``ropedreamer pairing-eval``: a robot's perception stream replayed from recorded trajectories
through the perception front end and the pairing rule: mis-pairings and refusals."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ropedreamer_core.commands.common import positive_int


def add_parser(sub) -> None:
    p = sub.add_parser(
        "pairing-eval",
        help="replay a split as a tracker's noisy frames and bare actions; count mis-pairings and refusals "
        "(writes pairing.json and pairing.md to --out; details: ropedreamer_core/evaluation/perception_pairing.py)",
    )
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--split", default="test", help="which split to replay: train, val, test or all (default test)")
    p.add_argument("--trajectories", type=positive_int, default=20, help="trajectories of the split (default 20)")
    p.add_argument("--points", type=positive_int, default=36, help="points per tracker frame (default 36)")
    p.add_argument("--sigmas-mm", type=float, nargs="+", default=[0.0, 1.0, 2.0], help="noise per axis [mm]")
    p.add_argument("--frames", type=positive_int, default=3, help="frames per settled rope (default 3)")
    p.add_argument("--flip", type=float, default=0.1, help="chance a settled rope is numbered from its other end")
    p.add_argument("--loss", type=float, default=0.0, help="chance an action message is lost (default 0)")
    p.add_argument("--held-tolerance-mm", type=float, help="held-point tolerance (default: the perception one)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--checkpoint",
        help="also forecast 50 steps from perceived warm-up ropes with this checkpoint ('shipped': the shipped one) "
        "and compare with forecasts from the recorded ropes (pairing.md's second table)",
    )
    p.add_argument("--starts", type=int, nargs="+", default=[0, 45], help="rollout starts per trajectory")
    p.add_argument("--out", required=True, help="directory for pairing.json and pairing.md")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.data.dataset import load_dataset
    from ropedreamer_core.evaluation.perception_pairing import pairing_report
    from ropedreamer_core.perception import PERCEPTION_HELD_POINT_TOLERANCE_M

    dataset = load_dataset(args.data)
    states, actions = dataset.subset(args.split)
    states, actions = states[: args.trajectories], actions[: args.trajectories]
    tolerance_m = PERCEPTION_HELD_POINT_TOLERANCE_M if args.held_tolerance_mm is None else 1e-3 * args.held_tolerance_mm
    rows = pairing_report(
        states.astype(float),
        actions.astype(float),
        dataset.link_length_m,
        args.points,
        [1e-3 * s for s in args.sigmas_mm],
        args.frames,
        tolerance_m,
        args.flip,
        args.loss,
        args.seed,
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    settings = {k: v for k, v in vars(args).items() if k != "func"} | {"held_tolerance_m": tolerance_m}
    (out / "pairing.json").write_text(json.dumps({"settings": settings, "rows": rows}, indent=1) + "\n")
    lines = [
        f"{len(states)} trajectories of {args.data} ({args.split}), {args.points} points per frame, "
        f"{args.frames} frames per settled rope, flip {args.flip:g}, action loss {args.loss:g}, "
        f"held-point tolerance {1e3 * tolerance_m:g} mm",
        "",
        "| noise [mm] | actions | lost | steps | mis-paired | dropped | refused frames | flipped frames "
        "| turned round |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['sigma_mm']:g} | {r['actions']} | {r['lost']} | {r['steps']} | {r['mispaired']} | {r['dropped']} "
            f"| {r['refused_frames']} | {r['flips_sent']} | {r['flips_undone']} |"
        )
    if args.checkpoint:
        lines += ["", *_forecast_table(args, states, actions)]
    text = "\n".join(lines) + "\n"
    (out / "pairing.md").write_text(text)
    print(text + f"pairing.json and pairing.md in {out}")


def _forecast_table(args: argparse.Namespace, states, actions) -> list[str]:
    """Forecast RMSE from perceived warm-up ropes at each noise level against the recorded ropes."""
    import numpy as np

    from ropedreamer_core.evaluation.perception_pairing import perceived_forecast_rmse_mm
    from ropedreamer_core.models.checkpoint import load_checkpoint
    from ropedreamer_core.pretrained import default_checkpoint

    path = default_checkpoint() if args.checkpoint == "shipped" else args.checkpoint
    forecaster = load_checkpoint(path).forecaster("fast")
    steps = (1, 10, 50)
    lines = [
        f"Forecasts of {path} ({forecaster.description}) from 5 warm-up ropes, 50 steps, starts {args.starts} "
        "(rollouts whose warm-up paired into 5 states):",
        "",
        "| warm-up ropes | rollouts | " + " | ".join(f"RMSE t={t} [mm]" for t in steps) + " |",
        "|---|---|" + "---|" * len(steps),
    ]
    for sigma_mm in [0.0, *[s for s in args.sigmas_mm if s > 0]]:
        rollouts = perceived_forecast_rmse_mm(
            forecaster,
            states.astype(float),
            actions.astype(float),
            args.points,
            1e-3 * sigma_mm,
            args.frames,
            tuple(args.starts),
            args.seed,
        )
        paired = rollouts[~np.isnan(rollouts).any(axis=1)]  # NaN: the warm-up did not pair
        errors = paired.mean(axis=0) if len(paired) else np.full(rollouts.shape[1], np.nan)
        what = "recorded (clean)" if sigma_mm == 0 else f"tracker, {sigma_mm:g} mm"
        lines.append(
            f"| {what} | {len(paired)} of {len(rollouts)} | " + " | ".join(f"{errors[t - 1]:.1f}" for t in steps) + " |"
        )
    return lines
