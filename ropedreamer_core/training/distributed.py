"""Data-parallel training under ``torchrun`` (``ropedreamer train --distributed``).

Every rank holds the whole training split and draws the same epoch windows from ``(seed, epoch)``;
each global batch of ``batch_size`` windows is cut into ``world_size`` equal, contiguous shards,
one per rank, and DistributedDataParallel averages the gradients. Since every loss is a mean over
its windows, one step equals a single-process step on the whole batch (tested). A last batch
that does not divide drops its remainder (fewer than ``world_size`` windows), so a run is
deterministic for a given world size. Rank 0 writes checkpoints, metrics and plots; a resumed
run must use the same world size.

Backends: ``nccl`` on CUDA (one GPU per rank, ``LOCAL_RANK``), ``gloo`` on CPU.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import torch
import torch.distributed as dist

_TORCHRUN_VARIABLES = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


@dataclasses.dataclass(frozen=True)
class Ranks:
    """Where this process sits in the run: ``rank`` of ``world_size``, ``local_rank`` on its node."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    def shard(self, rows: np.ndarray) -> np.ndarray:
        """This rank's equal, contiguous part of a global batch ``rows (n, ...)``; the remainder
        of ``n`` modulo ``world_size`` is dropped."""
        per_rank = len(rows) // self.world_size
        return rows[self.rank * per_rank : (self.rank + 1) * per_rank]

    def split(self, rows: np.ndarray) -> np.ndarray:
        """This rank's part of ``rows`` with nothing dropped (parts may differ by one; validation)."""
        return np.array_split(rows, self.world_size)[self.rank]

    def sum(self, values: dict[str, float]) -> dict[str, float]:
        """``values`` summed over the ranks (identity on one process)."""
        if not self.distributed or not values:
            return values
        keys = sorted(values)
        tensor = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64)
        if dist.get_backend() == "nccl":
            tensor = tensor.cuda()
        dist.all_reduce(tensor)
        return dict(zip(keys, tensor.cpu().tolist()))

    def from_main(self, value: object) -> object:
        """Rank 0's ``value`` on every rank (a picklable object; decisions that depend on time)."""
        if not self.distributed:
            return value
        box = [value]
        dist.broadcast_object_list(box, src=0)
        return box[0]


def launched_by_torchrun() -> bool:
    return "WORLD_SIZE" in os.environ and "RANK" in os.environ


def init_ranks(device: str) -> tuple[Ranks, torch.device]:
    """Join the process group that ``torchrun`` describes in the environment; returns this
    process's ranks and device (``cuda:LOCAL_RANK`` when CUDA is chosen, else the CPU)."""
    missing = [name for name in _TORCHRUN_VARIABLES if name not in os.environ]
    if missing:
        raise RuntimeError(
            f"--distributed runs under torchrun (missing {', '.join(missing)}); "
            "e.g. torchrun --nproc-per-node 2 -m ropedreamer_core train --distributed ..."
        )
    ranks = Ranks(int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"]), int(os.environ["LOCAL_RANK"]))
    use_cuda = device.startswith("cuda") or (device == "auto" and torch.cuda.is_available())
    if use_cuda:
        torch.cuda.set_device(ranks.local_rank)
        chosen = torch.device("cuda", ranks.local_rank)
    else:
        chosen = torch.device("cpu")
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if use_cuda else "gloo")
    return ranks, chosen


def leave(barrier: bool = True) -> None:
    """Leave the process group: after the last collective (``barrier``), or at once on an error."""
    if dist.is_initialized():
        if barrier:
            dist.barrier()
        dist.destroy_process_group()


class LossModule(torch.nn.Module):
    """``model.loss`` as ``forward``, so that DistributedDataParallel sees (and syncs) the step."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(
        self, states: torch.Tensor, actions: torch.Tensor, error, targets: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        if targets is None:  # every family; clean targets apart from noisy inputs: the RSSMs
            return self.model.loss(states, actions, error=error)
        return self.model.loss(states, actions, error=error, targets=targets)
