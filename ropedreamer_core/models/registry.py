"""Named model configurations (``--model`` values), the model families and the paper's
parameter counts.

- ``rssm-<size>``: RopeDreamer (table I); ``rssm-det-<size>``: its deterministic-state ablation;
  ``rssm-res-<size>``: RopeDreamer-Res, beyond the paper (each forecast step a change of the
  previous rope, links and grasp exact; :mod:`ropedreamer_core.models.residual_rssm`);
- ``ganet-<size>``: GA-Net (table II); ``ganet-quat-<size>``: GA-Net on the quaternionic chain;
  ``ganet-abs-<size>``: GA-Net predicting next positions instead of their change;
- ``inbilstm-<size>``: IN-BiLSTM (table II).

``tiny`` sizes of each family train in minutes on a CPU (tests, demo).
"""

from __future__ import annotations

import dataclasses

from torch import nn

from ropedreamer_core.models.base import ModelConfig
from ropedreamer_core.models.ganet import GANet, GANetConfig
from ropedreamer_core.models.inbilstm import INBiLSTM, INBiLSTMConfig
from ropedreamer_core.models.residual_rssm import ResidualRSSM, ResidualRSSMConfig
from ropedreamer_core.models.rssm import RSSM, RSSMConfig

FAMILIES: dict[str, tuple[type[ModelConfig], type[nn.Module]]] = {
    "rssm": (RSSMConfig, RSSM),
    "rssm-res": (ResidualRSSMConfig, ResidualRSSM),
    "ganet": (GANetConfig, GANet),
    "inbilstm": (INBiLSTMConfig, INBiLSTM),
}
"""Checkpoint ``kind`` -> (config class, model class)."""

_RSSM_SIZES: dict[str, dict] = {
    "s": dict(d_embed=1024, d_action=1024, d_rnn=512, d_z=64, d_hidden=512),
    "m": dict(d_embed=1024, d_action=1024, d_rnn=512, d_z=64, d_hidden=1024),
    "l": dict(d_embed=2048, d_action=512, d_rnn=1024, d_z=64, d_hidden=2048),
    "tiny": dict(d_embed=128, d_action=64, d_rnn=128, d_z=16, d_hidden=128),
}
_GANET_SIZES: dict[str, dict] = {
    "xs": dict(d_model=144, d_hidden=150),
    "s": dict(d_model=288, d_hidden=150),
    "m": dict(d_model=432, d_hidden=150),
    "l1": dict(d_model=720, d_hidden=150),
    "l2": dict(d_model=432, d_hidden=2048),
    "xl": dict(d_model=1440, d_hidden=150),
    "tiny": dict(d_model=48, d_hidden=64, heads=4, layers=2),
}
_INBILSTM_SIZES: dict[str, dict] = {
    "s": dict(d_hidden=512, layers=3),
    "m": dict(d_hidden=512, layers=5),
    "l": dict(d_hidden=1024, layers=3),
    "tiny": dict(d_hidden=64, layers=1),
}

_PRESETS: dict[str, tuple[type[ModelConfig], dict]] = {}
for _size, _sizes in _RSSM_SIZES.items():
    _PRESETS[f"rssm-{_size}"] = (RSSMConfig, _sizes)
    _PRESETS[f"rssm-det-{_size}"] = (RSSMConfig, {**_sizes, "stochastic": False})
    _PRESETS[f"rssm-res-{_size}"] = (ResidualRSSMConfig, _sizes)
for _size, _sizes in _GANET_SIZES.items():
    _PRESETS[f"ganet-{_size}"] = (GANetConfig, _sizes)
for _size in ("xs", "tiny"):
    _PRESETS[f"ganet-quat-{_size}"] = (GANetConfig, {**_GANET_SIZES[_size], "representation": "chain"})
for _size in ("s", "tiny"):
    _PRESETS[f"ganet-abs-{_size}"] = (GANetConfig, {**_GANET_SIZES[_size], "delta": False})
for _size, _sizes in _INBILSTM_SIZES.items():
    _PRESETS[f"inbilstm-{_size}"] = (INBiLSTMConfig, _sizes)

MODEL_NAMES = tuple(_PRESETS)

PAPER_PARAMETERS = {
    # table I
    "rssm-s": 7.85e6, "rssm-m": 15.83e6, "rssm-l": 47.86e6,
    # table II
    "ganet-xs": 2.45e6, "ganet-s": 5.83e6, "ganet-m": 10.21e6, "ganet-l1": 21.94e6, "ganet-l2": 26.86e6,
    "ganet-xl": 68.69e6, "inbilstm-s": 18.64e6, "inbilstm-m": 31.28e6, "inbilstm-l": 74.52e6,
}  # fmt: skip
"""Parameter counts reported in the paper (the deterministic ablation has the same as its size)."""


def paper_parameters(name: str) -> float | None:
    """The paper's parameter count for ``name`` (``rssm-det-s`` counts as ``rssm-s``), if any."""
    return PAPER_PARAMETERS.get(name.replace("-det", ""))


def model_config(name: str, n_segments: int = 70, link_length_m: float = 0.01, **overrides) -> ModelConfig:
    """The configuration named ``name`` for a rope of ``n_segments`` links of ``link_length_m``;
    ``overrides`` set shared fields (frame, loss_space, pred_horizon, ...)."""
    if name not in _PRESETS:
        raise ValueError(f"unknown model {name!r}; choose one of {', '.join(MODEL_NAMES)}")
    config_cls, sizes = _PRESETS[name]
    return dataclasses.replace(config_cls(n_segments=n_segments, link_length_m=link_length_m, **sizes), **overrides)


def family_of(config: ModelConfig) -> str:
    """The checkpoint ``kind`` of a config."""
    for kind, (config_cls, _) in FAMILIES.items():
        if type(config) is config_cls:
            return kind
    raise TypeError(f"no model family for {type(config).__name__}")


def build_model(config: ModelConfig) -> nn.Module:
    """A freshly initialised model for ``config``."""
    return FAMILIES[family_of(config)][1](config)


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
