"""32 sampled forecasts against one plain forecast, fast and eager paths, side by side in one run.

``.venv/bin/python tools/bench_samples.py [--samples 32] [--rounds 2]``: the shipped checkpoint,
batch 1, a 5-state warm-up and a 50-action plan; median of 5 calls per round, rounds alternate.
"""

from __future__ import annotations

import argparse

import torch

from ropedreamer_core.models.bench import median_seconds
from ropedreamer_core.models.checkpoint import load_checkpoint
from ropedreamer_core.pretrained import default_checkpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=32)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    checkpoint = load_checkpoint(default_checkpoint())
    eager, fast = checkpoint.forecaster("eager"), checkpoint.forecaster("fast")
    rope = torch.zeros(1, 5, 70, 3)
    rope[..., 0] = torch.arange(70) * 0.01
    action = torch.tensor([[35.0, 0.03, 0.02]])
    warmup, plan = action.repeat(1, 4, 1), action.repeat(1, 50, 1)
    belief, fast_belief = eager.observe(rope, warmup), fast.observe(rope, warmup)
    generator = torch.Generator().manual_seed(0)
    print(f"{torch.get_num_threads()} threads; {fast.description}")
    for round_ in range(args.rounds):
        one_fast = median_seconds(lambda: fast.forecast(fast_belief, plan), 5)
        one_eager = median_seconds(lambda: eager.forecast(belief, plan), 5)
        sampled = median_seconds(lambda: eager.forecast_samples(belief, plan, args.samples, generator), 5)
        print(
            f"round {round_}: one forecast fast {1e3 * one_fast:.0f} ms, eager {1e3 * one_eager:.0f} ms; "
            f"{args.samples} samples {1e3 * sampled:.0f} ms = {sampled / one_fast:.1f}x fast, "
            f"{sampled / one_eager:.1f}x eager"
        )


if __name__ == "__main__":
    main()
