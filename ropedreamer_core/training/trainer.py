"""The training loop behind ``ropedreamer train``: seeded, resumable, early-stopped.

Under ``torchrun`` with ``distributed=True`` the same loop runs data-parallel
(:mod:`ropedreamer_core.training.distributed`); the checkpoints, metrics and resume are the same.

A run directory holds ``best.pt`` (best validation loss so far, or with ``select_on="forecast"``
best validation open-loop RMSE; a fine-tuning run's starting weights until an epoch beats them),
``last.pt`` (the end of the latest epoch, with optimizer state, to resume from), ``metrics.csv``
(one row per epoch) and ``loss_curves.png``.
Running the same command on the same directory resumes after a kill; every epoch draws its
windows and noise from ``(seed, epoch)``, so a resumed run repeats what the killed one would
have done.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import logging
import math
import os
import time
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np
import torch
from torch.nn.attention import SDPBackend, sdpa_kernel

from ropedreamer_core.data.dataset import RopeDataset, load_dataset
from ropedreamer_core.data.manifest import manifest_hash
from ropedreamer_core.evaluation.open_loop import WARMUP, mean_forecast_rmse_mm
from ropedreamer_core.models.base import ModelConfig
from ropedreamer_core.models.checkpoint import (
    Checkpoint,
    CheckpointError,
    load_checkpoint,
    read_checkpoint_dict,
    save_checkpoint,
)
from ropedreamer_core.models.forecaster import Forecaster
from ropedreamer_core.models.frames import FRAMES, mirror_y, reverse_chain
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.registry import MODEL_NAMES, build_model, model_config
from ropedreamer_core.models.rssm import RSSM
from ropedreamer_core.settings import check_settings, setting
from ropedreamer_core.training.distributed import LossModule, Ranks, init_ranks, leave
from ropedreamer_core.training.windows import epoch_windows, fixed_windows, gather

log = logging.getLogger(__name__)

BEST, LAST, METRICS, CURVES = "best.pt", "last.pt", "metrics.csv", "loss_curves.png"
_STOPPING = ("epochs", "patience", "max_minutes")
"""Settings a resumed run may change (to train longer)."""
CPU_BF16_ATTENTION = (SDPBackend.MATH,)
"""Attention kernels of bf16 training steps on CPU (GA-Net): the backward of PyTorch's own choice,
its CPU flash attention, is slow at GA-Net's 70 tokens of 24-wide heads; the math kernel trains
faster (measured by ``tools/bench_train.py``, figures in docs/training.md)."""


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """What ``ropedreamer train`` does; saved in every checkpoint of the run.

    The defaults are the paper's settings (Adam, lr 1e-4, batch 32, 200 epochs, early stopping
    after 10); :data:`PRESETS` names other recipes.
    """

    model: str = setting("rssm-s", "model to train", choices=MODEL_NAMES)
    epochs: int = setting(200, "at most this many epochs", low=1)
    batch_size: int = setting(32, "windows per batch", low=1)
    lr: float = setting(1e-4, "Adam learning rate (peak of the cosine schedule)", low=0.0)
    lr_schedule: str = setting(
        "constant",
        "constant, or cosine: linear warm-up over warmup_steps batches, then a cosine decay to lr/10 at the "
        "last batch of epochs",
        choices=("constant", "cosine"),
    )
    warmup_steps: int = setting(0, "batches of linear warm-up of the cosine schedule", low=0)
    window: int = setting(
        24, "states per training window (the pred loss rolls out pred_horizon steps inside it)", low=1
    )
    patience: int = setting(10, "early stopping after this many epochs without gain", low=1)
    select_on: str = setting(
        "loss",
        "what picks best.pt and counts as a gain for early stopping: loss (the validation loss, the paper's) or "
        "forecast (the validation split's open-loop RMSE [mm], 5 warm-up states and up to 50 steps, mean over "
        "steps: what evaluate scores)",
        choices=("loss", "forecast"),
    )
    seed: int = setting(0, "seed of the windows, noise and initial weights")
    max_batches_per_epoch: int = setting(
        0, "cap on batches per epoch (0: all windows of the training split)", low=0, flag="max-batches"
    )
    grad_clip: float = setting(100.0, "gradient norm clip", low=0.0)
    loss_space: str | None = setting(
        None,
        "errors of rope points after forward kinematics (positions) or of the state vector (state); "
        "default: the model's",
        choices=("state", "positions"),
    )
    direction_loss_weight: float | None = setting(
        None, "weight of the link-direction term beside the positions loss; default: the model's"
    )
    pred_horizon: int = setting(8, "open-loop steps of the pred loss", low=1)
    frame: str | None = setting(
        None,
        "windows relative to their first state: translated and rotated (canonical), translated (local), or as "
        "recorded (world); default: the model's",
        choices=FRAMES,
    )
    mirror: bool = setting(False, "mirror augmentation: half the windows reflected y -> -y (points and dy)")
    """The table scene is symmetric under the reflection (tested against the simulator)."""
    reverse: bool = setting(
        False, "reversal augmentation: half the windows numbered from the rope's other end (points and held segment)"
    )
    """:func:`~ropedreamer_core.models.frames.reverse_chain`, drawn independently of the mirror."""
    observation_noise_mm: float = setting(
        0.0,
        "noise augmentation: each training window's ropes get Gaussian noise of a sigma drawn in "
        "[0, this] mm per axis, smoothed as at inference; the targets stay clean (RSSMs; 0: off)",
        low=0.0,
        high=20.0,
    )
    train_trajectories: int = setting(
        0, "train on the first N trajectories of the training split (learning curves; 0: all)", low=0
    )
    replay: str = setting(
        "",
        "also train on every trajectory of this dataset (e.g. the paper's scene while adapting to your rope, "
        "against forgetting); trajectories longer than the data's are cut to its length; never validated on",
    )
    replay_trajectories: int = setting(
        0, "use at most this many of the replay dataset's trajectories, the first ones (0: all)", low=0
    )
    train_parts: str = setting(
        "",
        "train only these parts of the model, comma-separated (e.g. gru,prior_net,pred_decoder: the open-loop "
        "path of an RSSM; the others stay frozen); empty: every part",
    )
    init: str = setting(
        "",
        "start from this checkpoint's model, weights and normalisation (same model) instead of from scratch: "
        "fine-tuning, e.g. on bag2data output",
    )
    """This run's objective settings (pred_horizon, loss_space, direction weight) apply."""
    precision: str = setting(
        "fp32",
        "fp32, or bf16: the training forward pass under bfloat16 autocast (faster on CPUs with bf16 "
        "matrix units, docs/training.md; weights, optimizer and validation stay fp32)",
        choices=("fp32", "bf16"),
    )
    max_minutes: float = setting(
        0.0,
        "wall-clock budget of training + validation [min] (0: none): no epoch starts that would, at the last "
        "epoch's duration, end after it",
        low=0.0,
    )

    def __post_init__(self) -> None:
        check_settings(self)
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")
        if self.window < self.pred_horizon + 1:
            raise ValueError(f"window ({self.window}) must be at least pred_horizon + 1 ({self.pred_horizon + 1})")

    def learning_rate(self, step: int, total_steps: int) -> float:
        """The learning rate of batch ``step`` (0-based) of ``total_steps``."""
        if self.lr_schedule == "constant":
            return self.lr
        if step < self.warmup_steps:
            return self.lr * (step + 1) / self.warmup_steps
        progress = min(1.0, (step - self.warmup_steps) / max(1, total_steps - self.warmup_steps))
        return self.lr * (0.1 + 0.45 * (1.0 + math.cos(math.pi * progress)))


PRESETS: dict[str, dict] = {
    "paper": {},
    "fit": dict(lr=3e-4, lr_schedule="cosine", warmup_steps=200, batch_size=64, mirror=True, precision="bf16"),
    "adapt": dict(lr=1e-5, batch_size=16, mirror=True, epochs=100, patience=15, max_minutes=10.0, select_on="forecast"),
}
"""Named training recipes (``ropedreamer train --preset``): ``paper`` is the paper's settings
(the TrainConfig defaults); ``fit`` is what trained the shipped RopeDreamer-Res (higher peak lr
with warm-up and cosine decay, batch 64, mirror augmentation, bf16 autocast); ``adapt``
fine-tunes a checkpoint (``--init``) on a few recorded trajectories in at most 10 minutes: a
constant lr of 1e-5 (3e-5, 1e-4 and 3e-4 did worse, docs/your-own-rope.md), batches of 16 so that
10 trajectories make 3 steps per epoch, no warm-up, early stopping after 15 epochs without a
better validation forecast (with 10 trajectories, selecting on the loss instead forgot more of
the paper's scene and gained less on the other world at t = 50, docs/your-own-rope.md)."""


@dataclasses.dataclass
class Split:
    """One split of a dataset as tensors: ``points (N, T+1, L, 3)`` [m] and ``actions (N, T, 3)``
    ``[segment, dx_m, dy_m]``, both in the world frame."""

    points: torch.Tensor
    actions: torch.Tensor

    @classmethod
    def of(cls, dataset: RopeDataset, name: str) -> "Split":
        points, actions = dataset.subset(name)
        return cls(torch.from_numpy(points), torch.from_numpy(actions))

    def to(self, device: torch.device) -> "Split":
        return Split(self.points.to(device), self.actions.to(device))


def saved_train_config(saved: dict) -> dict:
    """A checkpoint's training settings with those added since it was saved at their defaults
    (every new setting defaults to what runs did before it existed), for comparing runs."""
    return {**dataclasses.asdict(TrainConfig()), **saved}


def choose_device(device: str = "auto") -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


class ModelInputs(NamedTuple):
    """Training windows as the model sees them: normalised ``states (n, window, D)``, ``actions
    (n, window - 1, 3)`` and, under observation noise, the clean ``targets (n, window, D)``."""

    states: torch.Tensor
    actions: torch.Tensor
    targets: torch.Tensor | None = None


def window_inputs(
    io: ModelIO,
    split: Split,
    rows: np.ndarray,
    window: int,
    mirrored: np.ndarray | None = None,
    reversed_: np.ndarray | None = None,
    noise: np.ndarray | None = None,
) -> ModelInputs:
    """Windows ``rows`` of ``split`` as the model sees them (:meth:`ModelIO.encode`): normalised
    state vectors ``(n, window, D)`` and actions ``(n, window - 1, 3)``; windows where
    ``mirrored (n,)`` is true are reflected y -> -y first, those where ``reversed_ (n,)`` is true
    numbered from the rope's other end. ``noise (n, window, L, 3)`` [m]: added to the ropes the
    model observes (then smoothed, as at inference), and the clean states in the same window
    frames come third, as the loss targets."""
    points, actions = gather(split.points, split.actions, rows, window)
    if mirrored is not None and mirrored.any():
        points, actions = mirror_y(points, actions, torch.from_numpy(mirrored).to(points.device))
    if reversed_ is not None and reversed_.any():
        points, actions = reverse_chain(points, actions, torch.from_numpy(reversed_).to(points.device))
    if noise is None:
        states, moves, _ = io.encode(points, actions)
        return ModelInputs(states, moves)
    noisy = points + torch.from_numpy(noise).to(points)
    states, moves, frame = io.encode(noisy, actions)
    return ModelInputs(states, moves, io.encode_states(points, frame))


def _batches(rows: np.ndarray, batch_size: int, limit: int) -> list[np.ndarray]:
    batches = [rows[i : i + batch_size] for i in range(0, len(rows), batch_size)]
    return batches[:limit] if limit else batches


@torch.no_grad()
def validation_loss(
    model: torch.nn.Module, io: ModelIO, split: Split, window: int, batch_size: int, ranks: Ranks = Ranks()
) -> dict[str, float]:
    """Mean loss parts over the fixed validation windows (eval mode: no sampling); under
    ``ranks`` each rank takes its part of the windows and the means are over all of them."""
    model.eval()
    rows = fixed_windows(split.points.shape[0], split.points.shape[1], window)
    totals: dict[str, float] = {}
    error = io.error()
    for batch in _batches(ranks.split(rows), batch_size, 0):
        inputs = window_inputs(io, split, batch, window)
        _, parts = model.loss(inputs.states, inputs.actions, error=error)
        for key, value in parts.items():
            totals[key] = totals.get(key, 0.0) + value * len(batch)
    totals = ranks.sum(totals)
    return {key: value / len(rows) for key, value in totals.items()}


def train_step(
    step: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    inputs: ModelInputs,
    error,
    config: TrainConfig,
    device: torch.device,
) -> dict[str, float]:
    """One optimizer step of ``step`` (a :class:`LossModule`, DDP-wrapped when distributed) on
    ``inputs`` (:func:`window_inputs`); returns the loss parts."""
    bf16 = config.precision == "bf16"
    with (
        sdpa_kernel(list(CPU_BF16_ATTENTION)) if bf16 and device.type == "cpu" else contextlib.nullcontext(),
        torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16),
    ):
        loss, parts = step(inputs.states, inputs.actions, error, inputs.targets)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(step.parameters(), config.grad_clip)
    optimizer.step()
    return parts


class _Metrics:
    """``metrics.csv`` (rewritten from the history, so a resumed run never duplicates rows) and
    TensorBoard scalars when tensorboard is installed."""

    def __init__(self, out: Path):
        self.path = out / METRICS
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tensorboard = SummaryWriter(str(out / "tensorboard"))
        except ImportError:
            self.tensorboard = None

    def write(self, history: list[dict]) -> None:
        with open(self.path, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(history[0]))
            writer.writeheader()
            writer.writerows(history)
        if self.tensorboard is not None:
            for key, value in history[-1].items():
                if key != "epoch":
                    self.tensorboard.add_scalar(key, value, history[-1]["epoch"])
            self.tensorboard.flush()


def train(
    data_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: TrainConfig,
    device: str = "auto",
    progress: Callable[[int, int, dict], None] | None = None,
    distributed: bool = False,
) -> dict:
    """Train (or resume) the run in ``out_dir``; returns the final ``training`` record.

    ``progress(done_batches, total_batches, postfix)`` is called after every batch (on rank 0).
    ``distributed``: this process is one rank of a ``torchrun`` launch (see
    :mod:`ropedreamer_core.training.distributed`).
    """
    if not distributed:
        return _train(data_dir, out_dir, config, Ranks(), choose_device(device), progress)
    ranks, dev = init_ranks(device)
    try:
        record = _train(data_dir, out_dir, config, ranks, dev, progress if ranks.is_main else None)
    except BaseException:
        leave(barrier=False)  # the other ranks may be inside a collective: do not wait for them
        raise
    leave()
    return record


def _train(
    data_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: TrainConfig,
    ranks: Ranks,
    dev: torch.device,
    progress: Callable[[int, int, dict], None] | None,
) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if config.batch_size % ranks.world_size:
        raise ValueError(f"batch size {config.batch_size} does not divide into {ranks.world_size} ranks")
    dataset = load_dataset(data_dir)
    n_states = dataset.states.shape[1]
    if config.window > n_states:
        raise ValueError(f"window of {config.window} states is longer than the trajectories ({n_states} states)")
    if dataset.split("val").size == 0 or dataset.split("train").size == 0:
        raise ValueError(f"{data_dir} needs at least one training and one validation trajectory (3 or more in all)")
    source = _init_checkpoint(config, dataset.n_segments, dataset.link_length_m) if config.init else None
    model_cfg = _model_config(config, dataset.n_segments, dataset.link_length_m, source)
    if config.window < model_cfg.min_window:
        raise ValueError(
            f"{config.model} needs windows of at least {model_cfg.min_window} states "
            f"for pred_horizon {config.pred_horizon}"
        )
    train_split, val_split = Split.of(dataset, "train"), Split.of(dataset, "val")
    if config.select_on == "forecast" and n_states <= WARMUP:
        raise ValueError(f"select_on forecast: trajectories of {n_states} states leave no step after {WARMUP} warm-up")
    if config.train_trajectories:
        if config.train_trajectories > train_split.points.shape[0]:
            raise ValueError(
                f"{data_dir} has {train_split.points.shape[0]} training trajectories, "
                f"fewer than {config.train_trajectories}"
            )
        train_split = Split(
            train_split.points[: config.train_trajectories], train_split.actions[: config.train_trajectories]
        )
    if config.replay:
        train_split = _with_replay(train_split, config, dataset.n_segments, dataset.link_length_m)
    torch.manual_seed(config.seed)
    model = build_model(model_cfg)
    if config.observation_noise_mm and not isinstance(model, RSSM):
        raise ValueError(f"observation_noise_mm: {config.model} has no loss on clean targets apart from its inputs")
    if source is not None:
        model.load_state_dict(source.model.state_dict())
        io = ModelIO(model_cfg, source.io.normalizer)
    else:
        io = ModelIO.fit(model_cfg, train_split.points, train_split.actions, config.window)
    train_split, val_split, io, model = train_split.to(dev), val_split.to(dev), io.to(dev), model.to(dev)
    optimizer = torch.optim.Adam(_trained_parameters(model, config.train_parts), lr=config.lr)
    step = LossModule(model)
    if ranks.distributed:
        n_val_windows = len(fixed_windows(val_split.points.shape[0], n_states, config.window))
        if n_val_windows < ranks.world_size:
            raise ValueError(f"{n_val_windows} validation windows cannot be shared by {ranks.world_size} ranks")
        step = torch.nn.parallel.DistributedDataParallel(step, device_ids=[dev.index] if dev.type == "cuda" else None)
    error = io.error()
    data_record = {
        "manifest_hash": manifest_hash(dataset.manifest),
        "path": str(data_dir),
        "n_trajectories": int(dataset.states.shape[0]),
    }
    state = {
        "epoch": 0,
        "history": [],
        "best_val": float("inf"),
        "best_epoch": None,  # the epoch best.pt holds (0: a fine-tune's starting weights; None: none yet)
        "bad_epochs": 0,
        "finished": "",
        "world_size": ranks.world_size,
    }
    val_arrays = dataset.subset("val")  # (points, actions) as numpy, for the forecasts of select_on forecast

    if (out / LAST).exists():
        state = _resume(out / LAST, config, data_record, model, optimizer, ranks.world_size)
        if state["finished"]:
            log.info("%s already finished (%s)", out, state["finished"])
            return _record(config, state)
        log.info("resuming %s at epoch %d", out, state["epoch"] + 1)
    elif source is not None:  # fine-tuning: an epoch must beat the starting weights to become best.pt
        state["initial_val"] = _validate(model, io, val_split, val_arrays, config, ranks)[_criterion(config)]
        state["best_epoch"] = 0
        if ranks.is_main:
            save_checkpoint(out / BEST, config.model, model, io, data_record, _record(config, state))

    metrics = _Metrics(out) if ranks.is_main else None
    n_train = train_split.points.shape[0]
    per_epoch = len(
        _batches(
            epoch_windows(n_train, n_states, config.window, np.random.default_rng(0)),
            config.batch_size,
            config.max_batches_per_epoch,
        )
    )
    total, done = per_epoch * config.epochs, per_epoch * state["epoch"]
    best_label = "val_mm" if config.select_on == "forecast" else "val"  # the progress bar's best so far
    for epoch in range(state["epoch"], config.epochs):
        rng = np.random.default_rng([config.seed, epoch])
        torch.manual_seed(int(rng.integers(2**62)) + ranks.rank)  # own sampling noise per rank
        rows = epoch_windows(n_train, n_states, config.window, rng)
        mirrored = rng.random(len(rows)) < 0.5 if config.mirror else np.zeros(len(rows), dtype=bool)
        reversed_ = rng.random(len(rows)) < 0.5 if config.reverse else np.zeros(len(rows), dtype=bool)
        model.train()
        noise_rng = np.random.default_rng([config.seed, epoch, 0x5E5])  # its own stream: other draws unchanged
        start, sums, count = time.perf_counter(), {}, 0
        for i, batch in enumerate(_batches(rows, config.batch_size, config.max_batches_per_epoch)):
            part = slice(i * config.batch_size, i * config.batch_size + len(batch))
            flips, turns = ranks.shard(mirrored[part]), ranks.shard(reversed_[part])
            batch = ranks.shard(batch)
            for group in optimizer.param_groups:
                group["lr"] = config.learning_rate(done, total)
            done += 1
            if not len(batch):  # a last batch smaller than the world size
                continue
            noise = None
            if config.observation_noise_mm:
                sigma_m = 1e-3 * config.observation_noise_mm * noise_rng.random(len(batch))
                shape = (len(batch), config.window, *train_split.points.shape[2:])
                noise = sigma_m[:, None, None, None] * noise_rng.standard_normal(shape)
            inputs = window_inputs(io, train_split, batch, config.window, flips, turns, noise)
            parts = train_step(step, optimizer, inputs, error, config, dev)
            for key, value in parts.items():
                sums[key] = sums.get(key, 0.0) + value * len(batch)
            count += len(batch)
            if progress:
                progress(
                    done,
                    total,
                    {"epoch": epoch + 1, "loss": f"{parts['loss']:.3g}", best_label: f"{state['best_val']:.3g}"},
                )
        sums = ranks.sum({**sums, "windows": count})
        count = sums.pop("windows")
        seconds = time.perf_counter() - start
        val = _validate(model, io, val_split, val_arrays, config, ranks)
        row = {
            "epoch": epoch + 1,
            **{f"train_{k}": v / count for k, v in sums.items()},
            **{f"val_{k}": v for k, v in val.items()},
        }
        row.update(seconds=seconds, windows_per_s=count / seconds, epoch_seconds=time.perf_counter() - start)
        state["history"].append(row)
        state["epoch"] = epoch + 1
        criterion = val[_criterion(config)]
        improved = criterion < state["best_val"]  # the best epoch of this run: patience counts from it
        if improved:
            state["best_val"], state["bad_epochs"] = criterion, 0
        else:
            state["bad_epochs"] += 1
        start = state.get("initial_val")  # a fine-tune's starting weights, as validated before epoch 1
        kept = improved and (start is None or criterion < start)  # best.pt: the best epoch, if it beats them
        if kept:
            state["best_epoch"] = epoch + 1
        if state["bad_epochs"] >= config.patience:
            state["finished"] = f"early stopping after epoch {epoch + 1}"
        elif epoch + 1 == config.epochs:
            state["finished"] = f"reached {config.epochs} epochs"
        elif _budget_spent(state["history"], config.max_minutes):
            state["finished"] = f"time budget of {config.max_minutes:g} min spent after epoch {epoch + 1}"
        state["finished"] = ranks.from_main(state["finished"])  # the budget is rank 0's clock
        if ranks.is_main:
            metrics.write(state["history"])
            training = _record(config, state)
            if kept:
                save_checkpoint(out / BEST, config.model, model, io, data_record, training)
            save_checkpoint(
                out / LAST, config.model, model, io, data_record, {**training, "optimizer": optimizer.state_dict()}
            )
            forecast = f", val forecast {val['forecast_mm']:.2f} mm" if "forecast_mm" in val else ""
            log.info(
                "epoch %d: train %.4g val %.4g%s (%.1f s)", epoch + 1, row["train_loss"], val["loss"], forecast, seconds
            )
        if state["finished"]:
            break
    if state["history"] and ranks.is_main:
        from ropedreamer_core.plots import plot_training_curves

        plot_training_curves(
            state["history"],
            out / CURVES,
            title=f"{config.model} on {data_dir}",
            initial=state.get("initial_val"),
            best_epoch=state["best_epoch"],
        )
    return _record(config, state)


def _criterion(config: TrainConfig) -> str:
    """The validation figure that picks best.pt (a key of :func:`_validate`'s result)."""
    return "forecast_mm" if config.select_on == "forecast" else "loss"


def _validate(
    model: torch.nn.Module,
    io: ModelIO,
    val_split: Split,
    val_arrays: tuple[np.ndarray, np.ndarray],
    config: TrainConfig,
    ranks: Ranks,
) -> dict[str, float]:
    """The validation loss parts, and with ``select_on="forecast"`` the mean open-loop RMSE [mm]
    of ``val_arrays`` (the validation split's points and actions) as ``forecast_mm`` (rank 0
    forecasts the whole split and tells the others)."""
    val = validation_loss(model, io, val_split, config.window, config.batch_size, ranks)
    if config.select_on == "forecast":
        val["forecast_mm"] = ranks.from_main(
            mean_forecast_rmse_mm(Forecaster(model, io), *val_arrays) if ranks.is_main else None
        )
    return val


def _budget_spent(history: list[dict], max_minutes: float) -> bool:
    """True when another epoch as long as the last one would end after ``max_minutes`` (0: never)."""
    if not max_minutes or not history:
        return False
    spent = sum(row.get("epoch_seconds", row["seconds"]) for row in history)
    return spent + history[-1].get("epoch_seconds", history[-1]["seconds"]) > 60 * max_minutes


def _model_config(config: TrainConfig, n_segments: int, link_length_m: float, source: Checkpoint | None) -> ModelConfig:
    """The model config of the run: ``config.model`` for this rope, or the model of ``source``
    (fine-tuning), with this run's training-objective overrides."""
    overrides = {k: getattr(config, k) for k in ("loss_space", "frame", "direction_loss_weight")}
    overrides = {k: v for k, v in overrides.items() if v is not None} | {"pred_horizon": config.pred_horizon}
    if source is None:
        return model_config(config.model, n_segments, link_length_m, **overrides)
    if overrides.get("frame", source.model.config.frame) != source.model.config.frame:
        raise ValueError(
            f"--init {config.init} works in the {source.model.config.frame} frame; fine-tuning cannot change it"
        )
    return dataclasses.replace(source.model.config, **overrides)


def _trained_parameters(model: torch.nn.Module, parts: str) -> list[torch.nn.Parameter]:
    """The parameters of the named top-level ``parts`` of ``model`` (all for ""), the others
    frozen; ``ValueError`` naming the model's parts for an unknown one."""
    if not parts:
        return list(model.parameters())
    names = [name.strip() for name in parts.split(",") if name.strip()]
    children = dict(model.named_children())
    unknown = [name for name in names if name not in children]
    if unknown or not names:
        raise ValueError(f"--train-parts {parts!r}: {type(model).__name__} has the parts {', '.join(children)}")
    model.requires_grad_(False)
    for name in names:
        children[name].requires_grad_(True)
    return [p for p in model.parameters() if p.requires_grad]


def _with_replay(train_split: Split, config: TrainConfig, n_segments: int, link_length_m: float) -> Split:
    """``train_split`` and the trajectories of ``config.replay`` (at most ``replay_trajectories``),
    each cut into as many pieces of the training split's length as it holds."""
    replay = load_dataset(config.replay)
    if replay.n_segments != n_segments or abs(replay.link_length_m - link_length_m) > 1e-9:
        raise ValueError(
            f"--replay {config.replay} holds ropes of {replay.n_segments} segments of "
            f"{1e3 * replay.link_length_m:g} mm, not {n_segments} of {1e3 * link_length_m:g} mm"
        )
    states, actions = replay.states, replay.actions
    if config.replay_trajectories:
        states, actions = states[: config.replay_trajectories], actions[: config.replay_trajectories]
    length = train_split.actions.shape[1]
    pieces = actions.shape[1] // length
    if pieces == 0:
        raise ValueError(
            f"--replay {config.replay} has trajectories of {actions.shape[1]} actions, fewer than the data's {length}"
        )
    cut_states = np.concatenate([states[:, k * length : (k + 1) * length + 1] for k in range(pieces)])
    cut_actions = np.concatenate([actions[:, k * length : (k + 1) * length] for k in range(pieces)])
    return Split(
        torch.cat([train_split.points, torch.from_numpy(cut_states)]),
        torch.cat([train_split.actions, torch.from_numpy(cut_actions)]),
    )


def _init_checkpoint(config: TrainConfig, n_segments: int, link_length_m: float) -> Checkpoint:
    """The checkpoint ``config.init`` to fine-tune from; ``ValueError`` unless it holds
    ``config.model`` for this rope."""
    try:
        source = load_checkpoint(config.init)
        source.check_rope(n_segments, link_length_m)
    except CheckpointError as error:
        raise ValueError(f"--init: {error}") from None
    if source.name != config.model:
        raise ValueError(f"--init {config.init} holds {source.name}, not {config.model}")
    return source


def _record(config: TrainConfig, state: dict) -> dict:
    return {
        "config": dataclasses.asdict(config),
        **{k: state[k] for k in ("epoch", "history", "best_val", "best_epoch", "bad_epochs", "finished", "world_size")},
        "initial_val": state.get("initial_val"),
    }


def _resume(
    path: Path,
    config: TrainConfig,
    data_record: dict,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    world_size: int,
) -> dict:
    payload = read_checkpoint_dict(path)
    saved = payload["training"]
    saved_config = saved_train_config(saved["config"])
    changed = sorted(k for k, v in dataclasses.asdict(config).items() if k not in _STOPPING and saved_config[k] != v)
    if changed:
        raise ValueError(f"{path.parent} holds a run with other settings ({', '.join(changed)}); use another --out")
    if payload["data"]["manifest_hash"] != data_record["manifest_hash"]:
        raise ValueError(f"{path.parent} was trained on other data ({payload['data']['path']}); use another --out")
    saved_world = saved.get("world_size", 1)
    if saved_world != world_size:
        raise ValueError(
            f"{path.parent} was trained on {saved_world} process(es); resume it with the same number, not {world_size}"
        )
    model.load_state_dict(payload["state_dict"])
    optimizer.load_state_dict(saved["optimizer"])
    state = {k: saved[k] for k in ("epoch", "history", "best_val", "bad_epochs", "finished")}
    state["initial_val"] = saved.get("initial_val")  # runs saved before it: None
    if "best_epoch" in saved:
        state["best_epoch"] = saved["best_epoch"]
    else:  # saved before it was recorded: best.pt was the run's lowest validation loss
        state["best_epoch"] = (
            min(state["history"], key=lambda row: row["val_loss"])["epoch"] if state["history"] else None
        )
    state["world_size"] = world_size
    if (
        state["epoch"] < config.epochs
        and state["bad_epochs"] < config.patience
        and not _budget_spent(state["history"], config.max_minutes)
    ):
        state["finished"] = ""  # stopping settings were raised: go on
    return state
