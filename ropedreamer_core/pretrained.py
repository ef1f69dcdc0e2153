"""The shipped pretrained checkpoint (model card: ``models/MODEL_CARD.md``) and where to find it.

One lookup, :func:`default_checkpoint`, used by ``ropedreamer evaluate``, the ROS predictor and the
demos. It searches, in order:

1. ``$ROPEDREAMER_MODELS`` (a directory holding the file), for checkpoints kept elsewhere;
2. ``models/`` of the source tree this package runs from (a checkout or an editable install);
3. ``<prefix>/share/ropedreamer/models`` of the Python environment, where a regular (wheel)
   install puts it (``[tool.setuptools.data-files]`` in ``pyproject.toml``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

SHIPPED_CHECKPOINT = "rssm_res_s_ds2000.pt"
"""File name of the shipped checkpoint."""

MODELS_ENV = "ROPEDREAMER_MODELS"


def checkpoint_search_path() -> list[Path]:
    """The directories :func:`default_checkpoint` looks in, in order."""
    places = [Path(os.environ[MODELS_ENV])] if os.environ.get(MODELS_ENV) else []
    places.append(Path(__file__).resolve().parents[1] / "models")
    places.append(Path(sys.prefix) / "share" / "ropedreamer" / "models")
    return places


def default_checkpoint() -> Path:
    """The shipped checkpoint; ``FileNotFoundError`` naming where it was looked for."""
    places = checkpoint_search_path()
    for place in places:
        if (place / SHIPPED_CHECKPOINT).is_file():
            return place / SHIPPED_CHECKPOINT
    raise FileNotFoundError(
        f"the shipped checkpoint {SHIPPED_CHECKPOINT} is in none of {', '.join(map(str, places))}; "
        f"set {MODELS_ENV} or pass a checkpoint explicitly"
    )
