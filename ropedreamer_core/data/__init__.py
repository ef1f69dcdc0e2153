"""Datasets of simulated rope trajectories: generation, storage and loading."""

from ropedreamer_core.data.dataset import RopeDataset, load_dataset
from ropedreamer_core.data.generate import GenerationSpec, generate_dataset

__all__ = ["GenerationSpec", "RopeDataset", "generate_dataset", "load_dataset"]
