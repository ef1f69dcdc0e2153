"""The native kernel built for this CPU (``-march=native``: its AVX-512 or AVX2 path) against the
portable build (``-march=x86-64``: plain C), side by side in one process.

``.venv/bin/python tools/bench_kernel_builds.py [--rounds 3]``: the shipped checkpoint, batch 1,
a 5-state warm-up and a 50-action plan through the fast path; median of 10 forecasts per build
and round, the builds alternating; the eager path beside them. Both builds land in a temporary
kernel cache.
"""

from __future__ import annotations

import argparse
import os
import tempfile

import torch

from ropedreamer_core.models import native
from ropedreamer_core.models.bench import median_seconds
from ropedreamer_core.models.checkpoint import load_checkpoint
from ropedreamer_core.pretrained import default_checkpoint


def forecaster_built_for(march: str, checkpoint):
    """The checkpoint's fast-path forecaster with the kernel built for ``march``."""
    os.environ["ROPEDREAMER_MARCH"] = march
    native.load.cache_clear()
    return checkpoint.forecaster("fast")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    os.environ["ROPEDREAMER_CACHE"] = tempfile.mkdtemp(prefix="ropedreamer-kernels-")
    checkpoint = load_checkpoint(default_checkpoint())
    builds = {march: forecaster_built_for(march, checkpoint) for march in ("native", "x86-64")}
    eager = checkpoint.forecaster("eager")
    rope = torch.zeros(1, 5, 70, 3)
    rope[..., 0] = torch.arange(70) * 0.01
    action = torch.tensor([[35.0, 0.03, 0.02]])
    warmup, plan = action.repeat(1, 4, 1), action.repeat(1, 50, 1)
    print(f"{torch.get_num_threads()} threads; CPU flags include: "
          f"{' '.join(f for f in ('avx512f', 'avx2', 'f16c', 'fma') if f in native.cpu_flags().split())}")  # fmt: skip
    beliefs = {march: f.observe(rope, warmup) for march, f in builds.items()}
    eager_belief = eager.observe(rope, warmup)
    for round_ in range(args.rounds):
        ms = {march: 1e3 * median_seconds(lambda: f.forecast(beliefs[march], plan), 10) for march, f in builds.items()}
        eager_ms = 1e3 * median_seconds(lambda: eager.forecast(eager_belief, plan), 10)
        print(
            f"round {round_}: 50-step forecast, native build {ms['native']:.1f} ms, portable build "
            f"{ms['x86-64']:.1f} ms ({ms['x86-64'] / ms['native']:.1f}x), eager {eager_ms:.1f} ms"
        )


if __name__ == "__main__":
    main()
