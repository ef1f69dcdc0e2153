"""The shipped pretrained checkpoint: ``models/rssm_s_ds200.pt`` at the repository root (model
card: ``models/MODEL_CARD.md``). Found relative to this source tree, i.e. in the editable
install the Makefile makes."""

from __future__ import annotations

from pathlib import Path

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "models" / "rssm_s_ds200.pt"
"""What ``ropedreamer evaluate`` and the ROS predictor use when no checkpoint is given."""


def default_checkpoint() -> Path:
    """The shipped checkpoint; ``FileNotFoundError`` with a hint when this install lacks it."""
    if not DEFAULT_CHECKPOINT.is_file():
        raise FileNotFoundError(f"the shipped checkpoint {DEFAULT_CHECKPOINT} is missing from this install; pass a checkpoint explicitly")
    return DEFAULT_CHECKPOINT
