"""Checkpoint files: one ``torch.save`` dict of plain data, loaded with ``weights_only=True``.

Keys: ``format`` ("ropedreamer-checkpoint"), ``format_version``, ``kind`` (model family, a key of
:data:`~ropedreamer_core.models.registry.FAMILIES`: "rssm", "rssm-res", "ganet" or "inbilstm"),
``name`` (e.g. "rssm-s"), ``config`` (the model config dataclass as a dict), ``state_dict``,
``normalizer`` (tensors of the :class:`Normalizer` of its :class:`ModelIO`; config + normaliser
rebuild the ModelIO), ``data`` (manifest hash and path of the training
data), ``training`` (epoch, metrics history, train config; ``optimizer`` state in ``last.pt``
files), ``versions`` and, in calibrated checkpoints only, ``calibration``
(:class:`~ropedreamer_core.uncertainty.Calibration` as plain lists, :func:`with_calibration`).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import torch

from ropedreamer_core import __version__
from ropedreamer_core.models.forecaster import Forecaster
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import FAMILIES, family_of
from ropedreamer_core.uncertainty import Calibration

FORMAT = "ropedreamer-checkpoint"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used; the message names the file and the problem."""


@dataclasses.dataclass
class Checkpoint:
    """A loaded checkpoint: the model (eval mode, on ``device``) and everything saved with it."""

    name: str
    model: torch.nn.Module
    io: ModelIO
    data: dict
    training: dict
    path: str
    calibration: Calibration | None = None
    """Scales of the sampled forecasts' radii, fitted on a validation split (``ropedreamer calibrate``)."""

    def forecaster(self, path: str = "eager") -> Forecaster:
        """A :class:`Forecaster` of this model; ``path="fast"`` for the fast inference path."""
        return Forecaster(self.model, self.io, path)

    def check_rope(self, n_segments: int, link_length_m: float) -> None:
        """Raise :class:`CheckpointError` unless the model was trained for this rope."""
        c = self.model.config
        if c.n_segments != n_segments or abs(c.link_length_m - link_length_m) > 1e-9:
            raise CheckpointError(
                f"{self.path} is for a rope of {c.n_segments} segments of {1e3 * c.link_length_m:g} mm, "
                f"not {n_segments} segments of {1e3 * link_length_m:g} mm"
            )


def save_checkpoint(
    path: str | os.PathLike,
    name: str,
    model: torch.nn.Module,
    io: ModelIO,
    data: dict,
    training: dict,
) -> None:
    """Write a checkpoint atomically (temporary file renamed into place)."""
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": family_of(model.config),
        "name": name,
        "config": dataclasses.asdict(model.config),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "normalizer": io.normalizer.state_dict(),
        "data": data,
        "training": training,
        "versions": {"ropedreamer": __version__, "torch": str(torch.__version__)},
    }
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def read_checkpoint_dict(path: str | os.PathLike) -> dict:
    """The raw checkpoint dict, validated for format and version."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # truncated zip, not a torch file, pickled code: all unusable
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise CheckpointError(f"{path} is not a readable checkpoint ({reason[:160]})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is a torch file but not a RopeDreamer checkpoint")
    if payload.get("format_version", 0) > FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has checkpoint format {payload['format_version']}, "
            f"newer than this version reads ({FORMAT_VERSION})"
        )
    if payload.get("kind") not in FAMILIES:
        raise CheckpointError(f"{path} holds an unknown model kind {payload.get('kind')!r}")
    return payload


def load_checkpoint(path: str | os.PathLike, device: str | torch.device = "cpu") -> Checkpoint:
    """Load a checkpoint for inference; raises :class:`CheckpointError` naming the problem."""
    payload = read_checkpoint_dict(path)
    config_cls, model_cls = FAMILIES[payload["kind"]]
    try:
        config = config_cls(**payload["config"])
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"{path}: its config does not fit this version ({error})") from None
    model = model_cls(config)
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as error:
        reason = str(error).splitlines()[1].strip() if len(str(error).splitlines()) > 1 else str(error)
        raise CheckpointError(f"{path}: its weights do not fit its config ({reason[:160]})") from None
    try:
        normalizer = Normalizer.from_state_dict(payload["normalizer"])
    except KeyError as error:
        raise CheckpointError(f"{path}: normalisation statistics lack {error}") from None
    if normalizer.state_mean.shape != (config.state_dim,):
        raise CheckpointError(f"{path}: normalisation statistics do not fit a rope of {config.n_segments} segments")
    try:
        calibration = Calibration.from_dict(payload["calibration"]) if "calibration" in payload else None
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{path}: its calibration is unreadable ({error})") from None
    return Checkpoint(
        name=payload["name"],
        calibration=calibration,
        model=model.to(device).eval(),
        io=ModelIO(config, normalizer).to(device),
        data=payload["data"],
        training=payload["training"],
        path=str(path),
    )


def with_calibration(source: str | os.PathLike, out: str | os.PathLike, calibration: Calibration) -> None:
    """Write checkpoint ``source`` again as ``out`` with ``calibration`` (atomically)."""
    payload = read_checkpoint_dict(source)
    payload["calibration"] = calibration.to_dict()
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, out)
