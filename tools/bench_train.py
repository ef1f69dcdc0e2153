"""Training throughput on CPU, side by side: windows/s per model, precision and attention kernel.

``.venv/bin/python tools/bench_train.py [--models ganet-s inbilstm-s rssm-res-s] [--seconds 20]``:
for each model, :func:`ropedreamer_core.training.trainer.train_step` on random windows of the
training shape (24 states, batch 32, the model's representation), in fp32 and bf16, with
PyTorch's default attention kernel choice and with the trainer's CPU choice
(:data:`~ropedreamer_core.training.trainer.CPU_BF16_ATTENTION`, bf16 only), timed in alternating rounds in one process;
prints windows/s and the ratio of the trainer's choice to the default.
"""

from __future__ import annotations

import argparse
import contextlib
import time
from unittest import mock

import torch

from ropedreamer_core.models.base import state_error
from ropedreamer_core.models.registry import build_model, model_config
from ropedreamer_core.models.representation import vector_size
from ropedreamer_core.training import trainer
from ropedreamer_core.training.distributed import LossModule

BATCH, WINDOW = 32, 24


def training_step(name: str, precision: str):
    """A function running one training step of a fresh ``name`` model on random windows."""
    torch.manual_seed(0)
    config = model_config(name)
    step = LossModule(build_model(config))
    optimizer = torch.optim.Adam(step.parameters(), lr=1e-4)
    states = torch.randn(BATCH, WINDOW, vector_size(config.representation, config.n_segments))
    segments = torch.randint(0, config.n_segments, (BATCH, WINDOW - 1, 1)).float()
    actions = torch.cat([segments, 0.1 * torch.randn(BATCH, WINDOW - 1, 2)], dim=-1)
    train_config = trainer.TrainConfig(model=name, precision=precision)
    inputs = trainer.ModelInputs(states, actions)
    return lambda: trainer.train_step(step, optimizer, inputs, state_error, train_config, torch.device("cpu"))


def pytorch_default_attention():
    """Within it, training steps use PyTorch's own attention kernel choice."""
    return mock.patch.object(trainer, "sdpa_kernel", lambda _: contextlib.nullcontext())


def compare(name: str, precision: str, seconds: float, rounds: int = 4) -> tuple[float, float]:
    """Windows/s with PyTorch's default attention and with the trainer's, timed in alternating rounds."""
    runs = {"default": training_step(name, precision), "trainer": training_step(name, precision)}
    counts, times = dict.fromkeys(runs, 0), dict.fromkeys(runs, 0.0)
    for k in range(rounds + 1):  # round 0 warms up
        for label, run in runs.items():
            with pytorch_default_attention() if label == "default" else contextlib.nullcontext():
                start, n = time.perf_counter(), 0
                while n == 0 or time.perf_counter() - start < seconds / rounds:
                    run()
                    n += 1
                if k:
                    counts[label] += n * BATCH
                    times[label] += time.perf_counter() - start
    return counts["default"] / times["default"], counts["trainer"] / times["trainer"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["ganet-s"])
    parser.add_argument("--seconds", type=float, default=20.0, help="timed training per row [s]")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"{args.threads} threads\n| model | precision | PyTorch's attention [windows/s] | the trainer's | ratio |")
    print("|---|---|---|---|---|")
    for name in args.models:
        for precision in ("fp32", "bf16"):
            default, chosen = compare(name, precision, args.seconds)
            print(f"| {name} | {precision} | {default:.2f} | {chosen:.2f} | {chosen / default:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
