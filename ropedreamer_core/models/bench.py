"""Inference and training speed of the model sizes (``ropedreamer bench-model``).

Latency and throughput do not depend on trained weights, so freshly initialised models of each
size are timed on random inputs of the paper's rope (L = 70).
"""

from __future__ import annotations

import contextlib
import statistics
import time
from typing import Callable

import torch

from ropedreamer_core.models.registry import build_model, model_config, parameter_count
from ropedreamer_core.models.representation import to_points


def _autocast(device: torch.device, dtype: torch.dtype):
    if dtype == torch.float32:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=dtype)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _median_seconds(fn: Callable[[], object], repeats: int, warmup: int, device: torch.device) -> float:
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _random_actions(batch: int, steps: int, n_segments: int, device: torch.device) -> torch.Tensor:
    segment = torch.randint(0, n_segments, (batch, steps, 1), device=device).float()
    return torch.cat([segment, torch.randn(batch, steps, 2, device=device)], dim=-1)


def benchmark_model(
    name: str,
    device: torch.device,
    dtype: torch.dtype = torch.float32,
    step_repeats: int = 200,
    rollout_batch: int = 1024,
    rollout_steps: int = 10,
    train_batches: int = 3,
) -> dict[str, float]:
    """Figures of one model: batch-1 step latency (median of ``step_repeats``, one action
    rolled out from a warmed-up belief and decoded to a state vector), a batched rollout (latent
    states only, for models that have them; decoded state vectors; rope points), and training
    windows/s (batch 32, window 24)."""
    config = model_config(name)
    model = build_model(config).to(device).eval()
    result: dict[str, float] = {"parameters": parameter_count(model)}

    def belief(batch: int):
        states = torch.randn(batch, 2, config.state_dim, device=device)
        return model.observe(states, _random_actions(batch, 1, config.n_segments, device)).last()

    with torch.no_grad(), _autocast(device, dtype):
        one, action = belief(1), _random_actions(1, 1, config.n_segments, device)
        result["step_ms_batch1"] = 1e3 * _median_seconds(lambda: model.rollout(one, action), step_repeats, 20, device)
        start = belief(rollout_batch)
        plan = _random_actions(rollout_batch, rollout_steps, config.n_segments, device)
        if hasattr(model, "imagine"):
            result["rollout_latent_ms"] = 1e3 * _median_seconds(lambda: model.imagine(start, plan), 5, 2, device)
        result["rollout_ms"] = 1e3 * _median_seconds(lambda: model.rollout(start, plan), 5, 2, device)
        result["rollout_points_ms"] = 1e3 * _median_seconds(
            lambda: to_points(model.rollout(start, plan).float(), config.representation, config.link_length_m),
            5,
            2,
            device,
        )
    if train_batches:
        model.train()
        optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
        states = torch.randn(32, 24, config.state_dim, device=device)
        actions = _random_actions(32, 23, config.n_segments, device)

        def train_step() -> None:
            loss, _ = model.loss(states, actions)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()

        result["train_windows_per_s"] = 32 / _median_seconds(train_step, train_batches, 1, device)
    return result
