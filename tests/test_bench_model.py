"""bench-model's cost model: which matrix products count as memory-bound, and their sizes."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ropedreamer_core.models.bench import markdown_rows, measure_cost, with_floors
from ropedreamer_core.models.one_step import History
from ropedreamer_core.models.registry import build_model, model_config


def test_vector_products_count_weight_bytes_and_matrix_products_flops():
    weight, bias = torch.randn(256, 512), torch.randn(256)
    vector, rows = torch.randn(1, 512), torch.randn(8, 512)
    cost = measure_cost(lambda: (F.linear(vector, weight, bias), F.linear(rows, weight), rows[None] @ weight.T[None]))
    assert cost.vector_bytes == 256 * 512 * 4  # read once by the single vector
    assert cost.matrix_flops == 2 * (2 * 8 * 512 * 256)  # the 8-row product twice (mm and bmm)


def test_a_transformer_step_is_counted_product_by_product():
    torch.manual_seed(0)
    model = build_model(model_config("ganet-tiny", n_segments=10)).eval()
    d = model.config.state_dim
    history = History(torch.randn(1, d), torch.randn(1, d))
    action = torch.tensor([[3.0, 0.1, 0.0]])
    cost = measure_cost(lambda: model.step(history, action))
    layer_weights = sum(p.numel() for n, p in model.transformer.named_parameters() if p.dim() == 2)
    assert cost.matrix_flops >= 2 * 10 * layer_weights  # every token through every layer's matrices
    assert torch.backends.mha.get_fastpath_enabled()  # restored


def test_floors_add_memory_and_compute_time():
    limits = {"matmul_gflops_fp32": 100.0, "matmul_gflops_bf16": 400.0, "gemv_gbs_all": 50.0}
    result = {
        "fast_path": "PyTorch fp32 (its eager rollout)",
        "step_mflops": 10.0,
        "step_vector_mb": 5.0,
        "fast_step_mflops": 10.0,
        "fast_step_vector_mb": 2.5,
    }
    floors = with_floors(result, limits)
    assert abs(floors["forecast50_floor_ms_eager"] - 50 * (5.0 / 50 + 10.0 / 100)) < 1e-9  # 10 ms
    assert abs(floors["forecast50_floor_ms_fast"] - 50 * (2.5 / 50 + 10.0 / 100)) < 1e-9  # fp32 path: fp32 peak


def test_the_report_gives_sampled_forecasts_as_a_multiple_of_one_fast_forecast():
    row = {
        "model": "m",
        "fast_path": "p",
        "step_mflops": 1.0,
        "step_vector_mb": 1.0,
        "fast_step_mflops": 1.0,
        "fast_step_vector_mb": 1.0,
        "forecast50_ms_eager": 20.0,
        "forecast50_ms_fast": 10.0,
        "forecast50_floor_ms_fast": 5.0,
    }
    sampled, plain = markdown_rows([{**row, "samples_ms": 25.0}, row])[2:]
    assert sampled.endswith("| 25 | 2.5x |") and plain.endswith("| - | - |")
    assert len(sampled.split("|")) == len(markdown_rows([row])[0].split("|"))  # one cell per column
