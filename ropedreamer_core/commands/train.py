"""``ropedreamer train``: train a model on a dataset (the same command resumes)."""

from __future__ import annotations

import argparse
import os

from ropedreamer_core.commands.common import CliError
from ropedreamer_core.progress import progress_bar
from ropedreamer_core.settings import add_arguments, build, given
from ropedreamer_core.training.trainer import PRESETS, TrainConfig


def add_parser(sub) -> None:
    p = sub.add_parser("train", help="train a model on a dataset (re-run the same command to resume)")
    p.add_argument("--data", required=True, help="dataset directory (from generate)")
    p.add_argument("--out", required=True, help="run directory: best.pt, last.pt, metrics.csv")
    p.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="paper",
        help=(
            "training recipe: paper (default: the paper's settings), fit (lr 3e-4 with warm-up and cosine decay, "
            "batch 64, mirror augmentation, bf16) or adapt (fine-tuning --init on a few recorded trajectories: "
            "lr 1e-5, batch 16, mirror, selected on validation forecasts, at most 100 epochs and 10 minutes); "
            "the flags below override it"
        ),
    )
    add_arguments(p, TrainConfig, unset=True)
    p.add_argument("--device", default="auto", help="auto (CUDA if present), cpu or cuda")
    p.add_argument(
        "--distributed",
        action="store_true",
        help="one rank of a torchrun launch: data-parallel (DDP; gloo on CPU, NCCL on GPU); "
        "e.g. torchrun --nproc-per-node 2 -m ropedreamer_core train --distributed ...",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ropedreamer_core.training.distributed import launched_by_torchrun
    from ropedreamer_core.training.trainer import train

    config = build(TrainConfig, {**PRESETS[args.preset], **given(args, TrainConfig)})
    if launched_by_torchrun() and int(os.environ["WORLD_SIZE"]) > 1 and not args.distributed:
        raise CliError(f"started by torchrun as {os.environ['WORLD_SIZE']} processes: add --distributed")
    bar = progress_bar("train", "batch")
    record = train(args.data, args.out, config, device=args.device, progress=bar, distributed=args.distributed)
    bar.close()
    history = record["history"]
    if history and int(os.environ.get("RANK", "0")) == 0:
        key = "val_forecast_mm" if record["config"]["select_on"] == "forecast" else "val_loss"
        say = (
            (lambda v: f"validation forecast {v:.2f} mm")
            if key == "val_forecast_mm"
            else (lambda v: f"validation loss {v:.4g}")
        )
        best_epoch = record["best_epoch"]
        if best_epoch:
            best = next(row for row in history if row["epoch"] == best_epoch)
            chosen = f"best {say(best[key])} at epoch {best_epoch} (best.pt)"
        elif best_epoch == 0:
            chosen = f"no epoch beat the starting checkpoint's {say(record['initial_val'])}: best.pt holds its weights"
        else:
            chosen = "no epoch had a finite validation figure: no best.pt"
        print(
            f"{args.out}: {record['finished'] or 'stopped'}; {chosen}, "
            f"{sum(r['seconds'] for r in history):.0f} s training, metrics in metrics.csv"
        )
