"""Inference speed against the machine's limits (``ropedreamer bench-model``).

Three measured limits of the machine: the matmul peak (a 1024^3 product, fp32 and bf16, all
threads) and the matrix-vector bandwidth (fp32 products over 24 MB of matrices, more than the L2
caches hold, on one thread and on all). Per model:

- the cost of a batch-1 forecast, from the matrix products it runs (recorded op by op): a
  product of a single vector reads its weights once and is bound by memory (its weight bytes
  count), a product of many rows is bound by compute (its FLOPs count); per step;
- a 50-step batch-1 forecast and, for the RSSMs, 1,024 plans x 10 steps decoded to rope points,
  eager fp32 and the fast path side by side in one run, with their ratio;
- for models with a prior (the stochastic RSSMs), :data:`SAMPLES` sampled forecasts of the same
  50-step plan (``Forecaster.forecast_samples``, eager), as a multiple of one fast-path forecast;
- each figure's floor: weight bytes / bandwidth + FLOPs / matmul peak, at the precision the path
  computes in (the native kernel: its fp16 weights; bf16 products: the bf16 peak);
  "of floor" is floor / measured (100% would be at the limit).

Latency does not depend on trained weights, so models are freshly initialised unless a checkpoint
is given (then its model is timed through the :class:`Forecaster`, the path every caller uses).
"""

from __future__ import annotations

import statistics
import time
from typing import Callable

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from ropedreamer_core.models.fast import RSSMFastPath, fast_dtype
from ropedreamer_core.models.forecaster import Forecaster
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import build_model, model_config, parameter_count
from ropedreamer_core.models.rssm import RSSM

FORECAST_STEPS = 50
BATCH, BATCH_STEPS = 1024, 10
SAMPLES = 32
"""Sampled forecasts timed per model with a prior (docs/uncertainty.md)."""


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


_PRODUCTS = {torch.ops.aten.mm: 0, torch.ops.aten.bmm: 0, torch.ops.aten.addmm: 1, torch.ops.aten.baddbmm: 1}


class MatmulCost(TorchDispatchMode):
    """Records the matrix products run inside it: ``vector_bytes``, the right-hand (weight)
    bytes of products of one row (memory-bound), and ``matrix_flops``, the FLOPs of the others."""

    def __init__(self):
        super().__init__()
        self.vector_bytes, self.matrix_flops = 0.0, 0.0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        first = _PRODUCTS.get(func.overloadpacket)
        if first is not None:
            a, b = args[first], args[first + 1]
            batch = a.shape[0] if a.dim() == 3 else 1
            rows, inner, cols = a.shape[-2], a.shape[-1], b.shape[-1]
            if rows == 1:
                self.vector_bytes += batch * inner * cols * b.element_size()
            else:
                self.matrix_flops += 2.0 * batch * rows * inner * cols
        return func(*args, **(kwargs or {}))


def measure_cost(fn: Callable[[], object]) -> MatmulCost:
    """The :class:`MatmulCost` of ``fn()`` (PyTorch's fused attention fast path off, so that a
    Transformer's products are seen one by one)."""
    fastpath = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        with torch.no_grad(), MatmulCost() as cost:
            fn()
    finally:
        torch.backends.mha.set_fastpath_enabled(fastpath)
    return cost


def native_weight_bytes(forecaster: Forecaster) -> float | None:
    """Bytes of the native kernel's weight matrices (fp16), all read at every batch-1 step."""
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


def benchmark_model(name: str, checkpoint: str | None = None, repeats: int = 20) -> dict[str, float | str]:
    """The figures of one model (module docstring); the batched rollout for the RSSMs only."""
    if checkpoint:
        from ropedreamer_core.models.checkpoint import load_checkpoint

        loaded = load_checkpoint(checkpoint)
        eager, fast = loaded.forecaster("eager"), loaded.forecaster("fast")
        name = f"{loaded.name} ({checkpoint})"
    else:
        eager, fast = _fresh_forecaster(name, "eager"), _fresh_forecaster(name, "fast")
    model, c = eager.model, eager.model.config
    points, still, plan = _inputs(c.n_segments, c.link_length_m, 1, FORECAST_STEPS)
    belief, fast_belief = eager.observe(points, still), fast.observe(points, still)
    eager_cost = measure_cost(lambda: eager.forecast(belief, plan))
    result: dict[str, float | str] = {
        "model": name,
        "parameters": parameter_count(model),
        "fast_path": fast.description,
        "step_mflops": eager_cost.matrix_flops / FORECAST_STEPS / 1e6,
        "step_vector_mb": eager_cost.vector_bytes / FORECAST_STEPS / 1e6,
    }
    native_bytes = native_weight_bytes(fast)
    if native_bytes is not None:  # the kernel's weights at every step, plus the plan's gates product
        gates = fast._fast._gate_weight
        result["fast_step_vector_mb"] = native_bytes / 1e6
        result["fast_step_mflops"] = 2.0 * gates.numel() / 1e6
    else:
        fast_cost = measure_cost(lambda: fast.forecast(fast_belief, plan))
        result["fast_step_vector_mb"] = fast_cost.vector_bytes / FORECAST_STEPS / 1e6
        result["fast_step_mflops"] = fast_cost.matrix_flops / FORECAST_STEPS / 1e6
    result["forecast50_ms_eager"] = 1e3 * median_seconds(lambda: eager.forecast(belief, plan), repeats)
    result["forecast50_ms_fast"] = 1e3 * median_seconds(lambda: fast.forecast(fast_belief, plan), repeats)
    if eager.samples:
        generator = torch.Generator().manual_seed(0)
        sampled = lambda: eager.forecast_samples(belief, plan, SAMPLES, generator)  # noqa: E731
        result["samples_ms"] = 1e3 * median_seconds(sampled, max(3, repeats // 4))
    if isinstance(model, RSSM):
        points, still, plans = _inputs(c.n_segments, c.link_length_m, BATCH, BATCH_STEPS)
        fast.warm_up(BATCH)
        many, many_fast = eager.observe(points, still), fast.observe(points, still)
        result["batched_gflops_eager"] = measure_cost(lambda: eager.forecast(many, plans)).matrix_flops / 1e9
        compiled, fast._fast.compile = fast._fast.compile, False  # the same products, seen one by one
        result["batched_gflops_fast"] = measure_cost(lambda: fast.forecast(many_fast, plans)).matrix_flops / 1e9
        fast._fast.compile = compiled
        runs = max(3, repeats // 4)
        result["batched_ms_eager"] = 1e3 * median_seconds(lambda: eager.forecast(many, plans), runs, 1)
        result["batched_ms_fast"] = 1e3 * median_seconds(lambda: fast.forecast(many_fast, plans), runs, 1)
    return result


def with_floors(result: dict, limits: dict[str, float]) -> dict:
    """``result`` plus the floor [ms] of each timed figure (module docstring)."""
    fp32, bandwidth = limits["matmul_gflops_fp32"], limits["gemv_gbs_all"]
    bf16 = limits["matmul_gflops_bf16"] if fast_dtype(torch.device("cpu")) == torch.bfloat16 else fp32
    path = result["fast_path"]  # bf16 products: the native kernel's plan gates, autocast; else fp32
    fast_peak = bf16 if path.startswith("native") or path.endswith("bf16 autocast") else fp32
    floors = {
        "forecast50_floor_ms_eager": FORECAST_STEPS
        * (result["step_vector_mb"] / bandwidth + result["step_mflops"] / fp32),
        "forecast50_floor_ms_fast": FORECAST_STEPS
        * (result["fast_step_vector_mb"] / bandwidth + result["fast_step_mflops"] / fast_peak),
    }
    if "batched_gflops_fast" in result:
        floors["batched_floor_ms_eager"] = 1e3 * result["batched_gflops_eager"] / fp32
        floors["batched_floor_ms_fast"] = 1e3 * result["batched_gflops_fast"] / bf16
    return {**result, **floors}


def markdown_rows(results: list[dict]) -> list[str]:
    """The report as markdown lines: one table, eager and fast side by side."""
    lines = [
        "| model | fast path | per step: MFLOP, vector MB (eager; fast) | 50-step forecast ms: eager | fast "
        "| fast / eager | floor (fast) | of floor | 1024x10 to points ms: eager | fast | fast / eager "
        f"| floor (fast) | of floor | {SAMPLES} sampled 50-step forecasts ms | / one fast forecast |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        cells = [
            r["model"],
            r["fast_path"],
            f"{r['step_mflops']:.1f}, {r['step_vector_mb']:.1f}; {r['fast_step_mflops']:.1f}, "
            f"{r['fast_step_vector_mb']:.1f}",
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
        if "samples_ms" in r:
            cells += [f"{r['samples_ms']:.0f}", f"{r['samples_ms'] / r['forecast50_ms_fast']:.1f}x"]
        else:
            cells += ["-"] * 2
        lines.append("| " + " | ".join(cells) + " |")
    return lines
