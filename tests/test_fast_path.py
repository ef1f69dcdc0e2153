"""The fast inference path (``Forecaster(path="fast")``) against the fp32 eager reference: within
0.5 mm RMSE on the shipped checkpoint at batch 1 (native kernel) and in large batches (bf16), the
same rollouts for every family, and a working fallback without a C compiler."""

from __future__ import annotations

import platform

import numpy as np
import pytest
import torch

from ropedreamer_core.models import fast, native
from ropedreamer_core.models.checkpoint import load_checkpoint
from ropedreamer_core.models.registry import build_model, model_config
from ropedreamer_core.pretrained import default_checkpoint
from ropedreamer_core.sim.protocol import sample_trajectory_plan

TOLERANCE_M = 0.5e-3


def rmse_per_step(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``(H,)`` RMSE [m] over points and batch of two ``(B, H, L, 3)`` forecasts."""
    return (a - b).square().sum(-1).mean(dim=(0, 2)).sqrt()


@pytest.fixture(scope="module")
def shipped():
    return load_checkpoint(default_checkpoint())


def warm_up_and_plans(short_trajectory, batch: int, steps: int):
    """The first 5 states of the simulated trajectory, and ``batch`` random held plans from it."""
    plan, trajectory = short_trajectory
    points = torch.as_tensor(trajectory.states[:5], dtype=torch.float32)[None]
    actions = torch.as_tensor(trajectory.actions[:4], dtype=torch.float32)[None]
    rng = np.random.default_rng(7)
    plans = [sample_trajectory_plan(rng, points.shape[2], steps).actions for _ in range(batch)]
    plans = torch.as_tensor(np.stack(plans), dtype=torch.float32)
    plans[..., 0] = plan.grasp_segment
    return points, actions, plans


@pytest.mark.slow
def test_batch_one_fast_forecast_is_the_native_kernel_within_half_a_millimetre(shipped, short_trajectory):
    points, actions, plans = warm_up_and_plans(short_trajectory, 3, 50)
    eager, quick = shipped.forecaster(), shipped.forecaster("fast")
    assert quick.description.startswith("native fp16 kernel")
    for plan in plans:  # batch 1, one plan at a time
        reference = eager.predict(points, actions, plan[None])
        forecast = quick.predict(points, actions, plan[None])
        error = rmse_per_step(forecast, reference)
        assert error.max() <= TOLERANCE_M, f"fast path off by {1e3 * error.max():.3f} mm"
        assert error.max() > 0  # fp16 weights: a different computation, not the reference again
        assert reference[0, -1].sub(points[0, -1]).norm(dim=-1).mean() > 0.02  # the rope did move


@pytest.mark.slow
def test_large_batches_run_in_bf16_within_half_a_millimetre(shipped, short_trajectory):
    points, actions, plans = warm_up_and_plans(short_trajectory, fast.BF16_MIN_BATCH, 10)
    eager, quick = shipped.forecaster(), shipped.forecaster("fast")
    batch_points, batch_actions = points.expand(len(plans), -1, -1, -1), actions.expand(len(plans), -1, -1)
    reference = eager.predict(batch_points, batch_actions, plans)
    forecast = quick.predict(batch_points, batch_actions, plans)
    assert rmse_per_step(forecast, reference).max() <= TOLERANCE_M


def test_forecast_steps_decodes_only_the_asked_steps(shipped, short_trajectory):
    points, actions, plans = warm_up_and_plans(short_trajectory, 2, 12)
    for path in ("eager", "fast"):
        forecaster = shipped.forecaster(path)
        belief = forecaster.observe(points.expand(2, -1, -1, -1), actions.expand(2, -1, -1))
        full = forecaster.forecast(belief, plans)
        torch.testing.assert_close(forecaster.forecast(belief, plans, steps=[-1, 3]), full[:, [-1, 3]])


TINY = ["rssm-tiny", "rssm-det-tiny", "rssm-res-tiny", "ganet-tiny", "inbilstm-tiny"]


@pytest.mark.slow
@pytest.mark.parametrize("name", TINY)
@pytest.mark.parametrize("batch", [1, fast.BF16_MIN_BATCH])
def test_every_family_rolls_out_like_its_module(name, batch):
    torch.manual_seed(0)
    model = build_model(model_config(name, n_segments=10)).eval()
    g = torch.Generator().manual_seed(1)
    states = torch.randn(batch, 3, model.config.state_dim, generator=g)
    segments = torch.randint(0, 10, (batch, 8, 1), generator=g).float()
    moves = torch.cat([segments, 0.3 * torch.randn(batch, 8, 2, generator=g)], dim=-1)
    with torch.no_grad():
        belief = model.observe(states, moves[:, :2]).last()
        reference = model.rollout(belief, moves[:, 2:])
        quick = fast.fast_path(model).rollout(belief, moves[:, 2:])
    assert quick.shape == reference.shape and quick.dtype == torch.float32
    scale = reference.abs().max()
    assert (quick - reference).abs().max() <= 0.02 * scale  # fp16 / bf16 arithmetic, normalised units


@pytest.fixture
def fresh_kernel_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ROPEDREAMER_CACHE", str(tmp_path))
    native.load.cache_clear()
    yield tmp_path
    native.load.cache_clear()


def test_without_a_compiler_the_fast_path_falls_back_to_pytorch(
    fresh_kernel_cache, monkeypatch, shipped, short_trajectory
):
    monkeypatch.setenv("CC", str(fresh_kernel_cache / "no-such-compiler"))
    assert native.load() is None
    assert "no-such-compiler" in native.unavailable_reason()
    points, actions, plans = warm_up_and_plans(short_trajectory, 1, 20)
    quick = shipped.forecaster("fast")
    assert quick.description == "PyTorch (folded decoder)"
    reference = shipped.forecaster().predict(points, actions, plans)
    assert rmse_per_step(quick.predict(points, actions, plans), reference).max() < 1e-5  # fp32 folding only


VECTOR_FLAGS = {"avx512f"}, {"avx2", "f16c", "fma"}
"""CPU features of the kernel's vector paths (AVX-512; AVX2 with F16C and FMA)."""


@pytest.mark.skipif(
    platform.machine() != "x86_64" or not any(f <= set(native.cpu_flags().split()) for f in VECTOR_FLAGS),
    reason="compares the vector build with the portable one: needs an x86-64 CPU with AVX-512 or AVX2",
)
def test_the_portable_c_path_matches_the_vector_one(fresh_kernel_cache, monkeypatch, shipped, short_trajectory):
    """The kernel without vector units (``-march=x86-64``, a baseline x86-64 or a build for any)."""
    points, actions, plans = warm_up_and_plans(short_trajectory, 1, 20)
    avx = shipped.forecaster("fast").predict(points, actions, plans)
    native.load.cache_clear()
    monkeypatch.setenv("ROPEDREAMER_MARCH", "x86-64")
    portable = shipped.forecaster("fast")
    assert portable.description.startswith("native")
    assert list(fresh_kernel_cache.glob("native/*.so")).__len__() == 2  # a second build
    assert rmse_per_step(portable.predict(points, actions, plans), avx).max() < 1e-5


def test_a_segment_off_the_rope_is_refused(shipped, short_trajectory):
    points, actions, plans = warm_up_and_plans(short_trajectory, 1, 5)
    plans[0, 2, 0] = 70
    with pytest.raises(ValueError, match="segment"):
        shipped.forecaster("fast").predict(points, actions, plans)


def test_an_unknown_path_is_refused(shipped):
    with pytest.raises(ValueError, match="path must be one of eager, fast"):
        shipped.forecaster("turbo")


@pytest.mark.slow
def test_a_failing_compiler_leaves_large_batches_on_the_eager_step(monkeypatch, shipped, short_trajectory, caplog):
    import torch._inductor.config as inductor

    monkeypatch.setattr(inductor.cpp, "cxx", ("/no-such-c++",))
    torch._dynamo.reset()
    points, actions, plans = warm_up_and_plans(short_trajectory, fast.BF16_MIN_BATCH, 4)
    batch_points, batch_actions = points.expand(len(plans), -1, -1, -1), actions.expand(len(plans), -1, -1)
    quick = shipped.forecaster("fast")
    forecast = quick.predict(batch_points, batch_actions, plans)
    assert "torch.compile failed" in caplog.text and not quick._fast.compile
    reference = shipped.forecaster().predict(batch_points, batch_actions, plans)
    assert rmse_per_step(forecast, reference).max() <= TOLERANCE_M


@pytest.mark.parametrize("name", ["rssm-tiny", "rssm-res-tiny"])
def test_the_kernel_gives_the_same_numbers_on_one_thread_and_two(name):
    """Two threads split the RSSM's products (barriers, double-buffered h and z) or run
    RopeDreamer-Res's chains side by side; every number is computed the same way either way."""
    torch.manual_seed(0)
    model = build_model(model_config(name, n_segments=10)).eval()
    g = torch.Generator().manual_seed(2)
    states = torch.randn(1, 3, model.config.state_dim, generator=g)
    moves = torch.cat([torch.randint(0, 10, (1, 30, 1), generator=g).float(), torch.randn(1, 30, 2, generator=g)], -1)
    with torch.no_grad():
        belief = model.observe(states, moves[:, :2]).last()
    path = fast.RSSMFastPath(model, threads=1)
    one = path.rollout(belief, moves[:, 2:])
    path.threads = 2
    for _ in range(20):  # races would show as differences in some runs
        assert torch.equal(path.rollout(belief, moves[:, 2:]), one)
