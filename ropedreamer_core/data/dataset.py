"""Loading a dataset directory written by the generator (format in :mod:`.manifest`)."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from ropedreamer_core.data import manifest as manifest_io


@dataclasses.dataclass(frozen=True)
class RopeDataset:
    """All trajectories of a dataset in trajectory order.

    ``states (N, T+1, L, 3)`` float32 [m], ``actions (N, T, 3)`` float32 ``[segment, dx_m, dy_m]``.
    """

    states: np.ndarray
    actions: np.ndarray
    manifest: dict

    @property
    def n_segments(self) -> int:
        return int(self.manifest["rope"]["n_segments"])

    @property
    def link_length_m(self) -> float:
        return float(self.manifest["rope"]["link_length_m"])

    def split(self, name: str) -> np.ndarray:
        """Trajectory numbers of split ``name`` (``train``, ``val``, ``test``, or ``all``: every
        trajectory, e.g. of another world a model never trained on)."""
        if name == "all":
            return np.arange(len(self.states), dtype=np.int64)
        if name not in self.manifest["split"]:
            raise KeyError(f"unknown split {name!r}; the dataset has {sorted(self.manifest['split'])}")
        return np.asarray(self.manifest["split"][name], dtype=np.int64)

    def subset(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(states, actions)`` of split ``name``."""
        index = self.split(name)
        return self.states[index], self.actions[index]


def load_dataset(directory: str | os.PathLike) -> RopeDataset:
    """Load a complete dataset; raises ``ValueError``/``FileNotFoundError`` naming the problem."""
    directory = Path(directory)
    manifest = manifest_io.read_manifest(directory)
    if not manifest.get("complete"):
        raise ValueError(f"{directory} holds an unfinished generation; run the same generate command again")
    states, actions, indices = [], [], []
    for name in manifest["shards"]:
        shard = manifest_io.read_shard(directory / name)
        states.append(shard["states"])
        actions.append(shard["actions"])
        indices.append(shard["indices"])
    index = np.concatenate(indices)
    if not np.array_equal(index, np.arange(index.size)):
        raise ValueError(f"{directory}: shards do not hold trajectories 0..{index.size - 1} in order")
    return RopeDataset(np.concatenate(states), np.concatenate(actions), manifest)
