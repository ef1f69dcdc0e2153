"""The shipped pretrained checkpoint (model card: MODEL_CARD.md beside it)."""

from __future__ import annotations

from pathlib import Path

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "rssm_s_ds200.pt"
"""What ``ropedreamer evaluate`` and the ROS predictor use when no checkpoint is given."""


def default_checkpoint() -> Path:
    """The shipped checkpoint; ``FileNotFoundError`` with a hint when this install lacks it."""
    if not DEFAULT_CHECKPOINT.is_file():
        raise FileNotFoundError(f"the shipped checkpoint {DEFAULT_CHECKPOINT} is missing from this install; pass a checkpoint explicitly")
    return DEFAULT_CHECKPOINT
