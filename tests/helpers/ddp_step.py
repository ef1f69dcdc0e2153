"""One training step, single-process or as one rank of ``torchrun`` (tests/test_distributed.py).

``python ddp_step.py OUT`` writes the gradients and the weights after one SGD step of each model
in :data:`MODELS` on the whole batch; under ``torchrun --nproc-per-node N`` each rank takes its
shard (:meth:`Ranks.shard`) of the same batch inside DistributedDataParallel, and rank 0 writes.
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.registry import build_model, model_config
from ropedreamer_core.training.distributed import LossModule, Ranks, init_ranks, launched_by_torchrun, leave
from ropedreamer_core.training.trainer import ModelInputs, TrainConfig, train_step

MODELS = ("rssm-det-tiny", "ganet-tiny", "inbilstm-tiny")
"""Deterministic in training (no sampled latents), so one step is a function of its batch."""
BATCH, WINDOW, SEGMENTS = 8, 10, 10


def batch() -> tuple[torch.Tensor, torch.Tensor]:
    """A fixed batch of ``BATCH`` random ropes (10 mm links) and actions of the held segment 4."""
    rng = np.random.default_rng(7)
    heading = np.cumsum(rng.normal(0.0, 0.3, size=(BATCH, WINDOW, SEGMENTS - 1)), axis=-1)
    links = 0.01 * np.stack([np.cos(heading), np.sin(heading), np.zeros_like(heading)], axis=-1)
    points = np.concatenate([np.zeros((BATCH, WINDOW, 1, 3)), np.cumsum(links, axis=2)], axis=2)
    points += rng.normal(0.0, 0.05, size=(BATCH, WINDOW, 1, 3)) * np.array([1.0, 1.0, 0.0])
    angle = rng.uniform(0.0, 2 * np.pi, size=(BATCH, WINDOW - 1))
    actions = np.stack([np.full_like(angle, 4.0), 0.05 * np.cos(angle), 0.05 * np.sin(angle)], axis=-1)
    return torch.tensor(points, dtype=torch.float32), torch.tensor(actions, dtype=torch.float32)


def main(out: str) -> None:
    ranks, device = init_ranks("cpu") if launched_by_torchrun() else (Ranks(), torch.device("cpu"))
    torch.set_num_threads(1)
    points, actions = batch()
    rows = ranks.shard(np.arange(BATCH))
    results = {}
    for name in MODELS:
        config = model_config(name, SEGMENTS, pred_horizon=4)
        torch.manual_seed(0)
        model = build_model(config)
        io = ModelIO.fit(config, points, actions, WINDOW)
        states, moves, _ = io.encode(points[rows], actions[rows])
        step = LossModule(model)
        if ranks.distributed:
            step = torch.nn.parallel.DistributedDataParallel(step)
        optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
        grads = {}

        def keep_grads(_optimizer, _args, _kwargs, grads=grads, model=model):
            grads.update({k: p.grad.clone() for k, p in model.named_parameters() if p.grad is not None})

        optimizer.register_step_pre_hook(keep_grads)
        train_step(step, optimizer, ModelInputs(states, moves), io.error(), TrainConfig(grad_clip=1e9), device)
        results[name] = {"grads": grads, "weights": {k: v.clone() for k, v in model.state_dict().items()}}
    if ranks.is_main:
        torch.save(results, out)
    if ranks.distributed:
        leave()


if __name__ == "__main__":
    main(sys.argv[1])
