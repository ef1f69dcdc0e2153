"""Inference speed against the machine's limits (``ropedreamer bench-model``).

Three measured limits of the machine: the matmul peak (a 1024^3 product, fp32 and bf16, all
threads) and the matrix-vector bandwidth (fp32 products over 24 MB of matrices, more than the L2
caches hold, on one thread and on all). Per model:

- the cost of one batch-1 forecast step: FLOPs (counted by PyTorch's FLOP counter over a
  rollout) and the bytes of weights it reads (the parameters the eager rollout touches, fp32;
  the fast path's own weights, fp16 in the native kernel);
- a 50-step batch-1 forecast and, for the RSSMs, 1,024 plans x 10 steps decoded to rope points,
  eager fp32 and the fast path side by side in one run, with their ratio;
- each figure's floor: the larger of FLOPs / matmul peak and weight bytes / bandwidth, at the
  precision the path computes in; "of floor" is floor / measured (1.0 would be at the limit).

Latency does not depend on trained weights, so models are freshly initialised unless a checkpoint
is given (then its model is timed through the :class:`Forecaster`, the path every caller uses).
"""

from __future__ import annotations

import statistics
import time
from typing import Callable

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

from ropedreamer_core.models.fast import RSSMFastPath, fast_dtype
from ropedreamer_core.models.forecaster import Forecaster
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import build_model, model_config, parameter_count
from ropedreamer_core.models.rssm import RSSM

FORECAST_STEPS = 50
BATCH, BATCH_STEPS = 1024, 10


def median_seconds(fn: Callable[[], object], repeats: int, warmup: int = 2) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def machine_limits(repeats: int = 20) -> dict[str, float]:
    """``matmul_gflops_fp32`` / ``_bf16`` (all threads) and ``gemv_gbs_1thread`` / ``_all`` [GB/s]."""
    a, b = torch.randn(1024, 1024), torch.randn(1024, 1024)
    limits = {"matmul_gflops_fp32": 2 * 1024**3 / median_seconds(lambda: a @ b, repeats) / 1e9}
    a16, b16 = a.bfloat16(), b.bfloat16()
    limits["matmul_gflops_bf16"] = 2 * 1024**3 / median_seconds(lambda: a16 @ b16, repeats) / 1e9
    matrices, x = [torch.randn(1536, 512) for _ in range(8)], torch.randn(512)  # 24 MB: beyond L2

    def sweep() -> None:
        for m in matrices:
            torch.mv(m, x)

    threads = torch.get_num_threads()
    for label, count in (("1thread", 1), ("all", threads)):
        torch.set_num_threads(count)
        limits[f"gemv_gbs_{label}"] = sum(m.nbytes for m in matrices) / median_seconds(sweep, repeats * 5) / 1e9
    torch.set_num_threads(threads)
    return limits


class _StorageLog(TorchDispatchMode):
    """Records the storages every op reads."""

    def __init__(self):
        super().__init__()
        self.storages: set[int] = set()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        for arg in torch.utils._pytree.tree_leaves((args, kwargs or {})):
            if isinstance(arg, torch.Tensor):
                self.storages.add(arg.untyped_storage().data_ptr())
        return func(*args, **(kwargs or {}))


def step_cost(model: torch.nn.Module, start, actions: torch.Tensor) -> tuple[float, float]:
    """FLOPs and fp32 weight bytes per step of ``model.rollout(start, actions)`` (batch 1)."""
    steps = actions.shape[1]
    with torch.no_grad(), FlopCounterMode(display=False) as flops:
        model.rollout(start, actions)
    log = _StorageLog()
    with torch.no_grad(), log:
        model.rollout(start, actions)
    read = sum(p.nbytes for p in model.parameters() if p.untyped_storage().data_ptr() in log.storages)
    return flops.get_total_flops() / steps, float(read)


def fast_weight_bytes(forecaster: Forecaster) -> float | None:
    """Bytes of the native kernel's weight matrices (fp16), read once per batch-1 step."""
    path = forecaster._fast
    if isinstance(path, RSSMFastPath) and path.library is not None:
        return float(sum(t.nbytes for t in path._weights.tensors if t.dtype == torch.float16))
    return None


def _fresh_forecaster(name: str, path: str) -> Forecaster:
    torch.manual_seed(0)
    config = model_config(name)
    model = build_model(config).eval()
    io = ModelIO(config, Normalizer.isotropic(config.state_dim, config.length_scale_m))
    return Forecaster(model, io, path)


def _inputs(n_segments: int, link_m: float, batch: int, steps: int, seed: int = 0):
    """A straight rope seen 5 times, 4 still actions, and ``batch`` random held plans."""
    g = torch.Generator().manual_seed(seed)
    points = torch.zeros(batch, 5, n_segments, 3)
    points[..., 0] = torch.arange(n_segments) * link_m
    still = torch.zeros(batch, 4, 3)
    still[..., 0] = n_segments // 2
    plan = torch.cat(
        [torch.full((batch, steps, 1), float(n_segments // 2)), 0.01 * torch.randn(batch, steps, 2, generator=g)], -1
    )
    return points, still, plan


def benchmark_model(
    name: str, checkpoint: str | None = None, repeats: int = 20, batched: bool | None = None
) -> dict[str, float | str]:
    """The figures of one model (module docstring); ``batched`` defaults to the RSSMs only."""
    if checkpoint:
        from ropedreamer_core.models.checkpoint import load_checkpoint

        loaded = load_checkpoint(checkpoint)
        eager, fast = loaded.forecaster("eager"), loaded.forecaster("fast")
        name = f"{loaded.name} ({checkpoint})"
    else:
        eager, fast = _fresh_forecaster(name, "eager"), _fresh_forecaster(name, "fast")
    model, c = eager.model, eager.model.config
    points, still, plan = _inputs(c.n_segments, c.link_length_m, 1, FORECAST_STEPS)
    belief = eager.observe(points, still)
    flops, weight_bytes = step_cost(model, belief.latent, eager.io.encode_actions(plan, belief.frame))
    result: dict[str, float | str] = {
        "model": name,
        "parameters": parameter_count(model),
        "fast_path": fast.description,
        "step_mflops": flops / 1e6,
        "step_weight_mb_fp32": weight_bytes / 1e6,
    }
    fast_bytes = fast_weight_bytes(fast)
    if fast_bytes is not None:
        result["step_weight_mb_fast"] = fast_bytes / 1e6
    fast_belief = fast.observe(points, still)
    result["forecast50_ms_eager"] = 1e3 * median_seconds(lambda: eager.forecast(belief, plan), repeats)
    result["forecast50_ms_fast"] = 1e3 * median_seconds(lambda: fast.forecast(fast_belief, plan), repeats)
    if batched if batched is not None else isinstance(model, RSSM):
        points, still, plans = _inputs(c.n_segments, c.link_length_m, BATCH, BATCH_STEPS)
        fast.warm_up(BATCH)
        many, many_fast = eager.observe(points, still), fast.observe(points, still)
        with FlopCounterMode(display=False) as counter:
            eager.forecast(many, plans)
        result["batched_gflops"] = counter.get_total_flops() / 1e9
        runs = max(3, repeats // 4)
        result["batched_ms_eager"] = 1e3 * median_seconds(lambda: eager.forecast(many, plans), runs, 1)
        result["batched_ms_fast"] = 1e3 * median_seconds(lambda: fast.forecast(many_fast, plans), runs, 1)
    return result


def with_floors(result: dict, limits: dict[str, float]) -> dict:
    """``result`` plus the floor [ms] of each timed figure (module docstring)."""
    bf16 = fast_dtype(torch.device("cpu")) == torch.bfloat16
    peak_fast = limits["matmul_gflops_bf16" if bf16 else "matmul_gflops_fp32"]
    bandwidth = limits["gemv_gbs_all"]
    steps = FORECAST_STEPS
    floors = {
        "forecast50_floor_ms_eager": steps
        * max(result["step_mflops"] / limits["matmul_gflops_fp32"], result["step_weight_mb_fp32"] / bandwidth),
    }
    fast_bytes = result.get("step_weight_mb_fast", result["step_weight_mb_fp32"])
    bf16_fast = bf16 and result["fast_path"].endswith("bf16 autocast")
    floors["forecast50_floor_ms_fast"] = steps * max(
        result["step_mflops"] / (peak_fast if bf16_fast else limits["matmul_gflops_fp32"]), fast_bytes / bandwidth
    )
    if "batched_gflops" in result:
        floors["batched_floor_ms_eager"] = 1e3 * result["batched_gflops"] / limits["matmul_gflops_fp32"]
        floors["batched_floor_ms_fast"] = 1e3 * result["batched_gflops"] / peak_fast
    return {**result, **floors}


def markdown_rows(results: list[dict]) -> list[str]:
    """The report as markdown lines: one table, eager and fast side by side."""
    lines = [
        "| model | fast path | MFLOP / step | weights MB / step (fp32; fast) | 50-step forecast ms: eager | fast "
        "| fast / eager | floor (fast) | of floor | 1024x10 to points ms: eager | fast | fast / eager "
        "| floor (fast) | of floor |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        fast_mb = f"; {r['step_weight_mb_fast']:.1f}" if "step_weight_mb_fast" in r else ""
        cells = [
            r["model"],
            r["fast_path"],
            f"{r['step_mflops']:.1f}",
            f"{r['step_weight_mb_fp32']:.1f}{fast_mb}",
            f"{r['forecast50_ms_eager']:.1f}",
            f"{r['forecast50_ms_fast']:.1f}",
            f"{r['forecast50_ms_eager'] / r['forecast50_ms_fast']:.1f}x",
            f"{r['forecast50_floor_ms_fast']:.1f}",
            f"{r['forecast50_floor_ms_fast'] / r['forecast50_ms_fast']:.0%}",
        ]
        if "batched_ms_fast" in r:
            cells += [
                f"{r['batched_ms_eager']:.0f}",
                f"{r['batched_ms_fast']:.0f}",
                f"{r['batched_ms_eager'] / r['batched_ms_fast']:.1f}x",
                f"{r['batched_floor_ms_fast']:.0f}",
                f"{r['batched_floor_ms_fast'] / r['batched_ms_fast']:.0%}",
            ]
        else:
            cells += ["-"] * 5
        lines.append("| " + " | ".join(cells) + " |")
    return lines
