"""Named model configurations (``--model`` values) and the paper's parameter counts."""

from __future__ import annotations

import dataclasses

from ropedreamer_core.models.rssm import RSSM, RSSMConfig

_SIZES: dict[str, dict] = {
    # table I of the paper
    "s": dict(d_embed=1024, d_action=1024, d_rnn=512, d_z=64, d_hidden=512),
    "m": dict(d_embed=1024, d_action=1024, d_rnn=512, d_z=64, d_hidden=1024),
    "l": dict(d_embed=2048, d_action=512, d_rnn=1024, d_z=64, d_hidden=2048),
    # small enough to train in minutes on a CPU (tests, demo)
    "tiny": dict(d_embed=128, d_action=64, d_rnn=128, d_z=16, d_hidden=128),
}

PAPER_PARAMETERS = {"rssm-s": 7.85e6, "rssm-m": 15.83e6, "rssm-l": 47.86e6}
"""Parameter counts reported in table I of the paper."""

MODEL_NAMES = tuple(f"rssm-{size}" for size in _SIZES) + tuple(f"rssm-det-{size}" for size in _SIZES)
"""``rssm-<size>``: RopeDreamer; ``rssm-det-<size>``: the deterministic-state ablation."""


def model_config(name: str, n_segments: int = 70, link_length_m: float = 0.01, **overrides) -> RSSMConfig:
    """The configuration named ``name`` for a rope of ``n_segments`` links of ``link_length_m``."""
    if name not in MODEL_NAMES:
        raise ValueError(f"unknown model {name!r}; choose one of {', '.join(MODEL_NAMES)}")
    size = name.rsplit("-", 1)[1]
    config = RSSMConfig(n_segments=n_segments, link_length_m=link_length_m, stochastic="-det-" not in name, **_SIZES[size])
    return dataclasses.replace(config, **overrides)


def parameter_count(model: RSSM) -> int:
    return sum(p.numel() for p in model.parameters())
