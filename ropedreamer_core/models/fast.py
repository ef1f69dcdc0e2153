"""The fast inference path: the forecasts of a model's own ``rollout``, in less time.

:func:`fast_path` wraps a trained model (eval mode) in an object with the model's
``rollout(start, actions)`` signature plus ``steps`` (the forecast steps a caller wants, default
all). What each family gets was chosen by measurement (``ropedreamer bench-model``):

- **RSSMs at batch 1** (a forecast for one plan): the whole rollout in one call of the native
  kernel (``rssm_kernel.c``: fp16 weights, fp32 arithmetic, no Python per step; RopeDreamer-Res
  runs its latent and state chains on two threads, the RSSM splits its one chain's products
  between two). Without a C compiler: the batched path.
- **RSSMs batched** (many plans): PyTorch with the action encoder and RopeDreamer-Res's decoder
  folded (a linear layer times the next one, one matrix where there were two); for batches of at
  least :data:`BF16_MIN_BATCH` each step is compiled (``torch.compile``, frozen weights) with bf16
  matmuls on AMX or CUDA, the rope geometry kept in fp32. The first batch of a new size compiles
  (:meth:`Forecaster.warm_up` does it at start-up); without a working compiler it runs eager.
- **One-step baselines**: IN-BiLSTM's own rollout under bf16 autocast on AMX/CUDA; GA-Net's in
  fp32 (bf16 measured no faster and less accurate; nothing faster found yet).

The RSSM paths stay within 0.5 mm RMSE of the fp32 eager forecast on the shipped checkpoint
(``tests/test_fast_path.py``); the one-step baselines' path is checked on tiny random models
only (within 2% of the states' scale). A fast path holds copies of the weights folded when it
was built: build a new one (a new :class:`Forecaster`) after changing the model's weights.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
from typing import NamedTuple

import torch
import torch.nn.functional as F

from ropedreamer_core.models import native
from ropedreamer_core.models.inbilstm import INBiLSTM
from ropedreamer_core.models.residual_rssm import ResidualLatent, ResidualRSSM
from ropedreamer_core.models.rssm import RSSM, Latent

BF16_MIN_BATCH = 64
"""Batches from this size run their matmuls in bf16 where the hardware has fast bf16; below it the
cast costs more than it saves."""


def cpu_has_amx_bf16() -> bool:
    """True when the CPU advertises AMX bf16 tiles (``amx_bf16`` in /proc/cpuinfo)."""
    return "amx_bf16" in native.cpu_flags().split()


def fast_dtype(device: torch.device) -> torch.dtype:
    """bf16 where the hardware has fast bf16 matmuls (CUDA, AMX CPUs), else float32."""
    return torch.bfloat16 if device.type == "cuda" or cpu_has_amx_bf16() else torch.float32


def _autocast(dtype: torch.dtype, device: torch.device, batch: int):
    """bf16 autocast for batches of at least :data:`BF16_MIN_BATCH` when ``dtype`` is bf16."""
    if batch < BF16_MIN_BATCH or dtype == torch.float32:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=dtype)


def _select(states: torch.Tensor, steps: list[int] | None) -> torch.Tensor:
    return states if steps is None else states[:, steps]


class _Folded(NamedTuple):
    """RopeDreamer-Res's prediction decoder with the state encoder's last layer folded in."""

    pre_weight: torch.Tensor  # (d_hidden, d_rnn + d_z): the first layer on [h, z]
    pre_bias: torch.Tensor  # (d_hidden,): its bias plus the embedding bias carried through
    encoder: torch.nn.Linear  # the state encoder's first layer (3 L -> d_hidden)
    folded: torch.Tensor  # (d_hidden, d_hidden): first layer (embedding part) @ encoder's last layer
    rest: torch.nn.Sequential  # the decoder after its first layer's ELU


def _fold(model: ResidualRSSM) -> _Folded:
    c = model.config
    first, embedding_layer = model.pred_decoder[0], model.state_encoder[2]
    split = c.d_rnn + c.d_z
    on_embedding = first.weight[:, split:].double()
    folded = (on_embedding @ embedding_layer.weight.double()).float()
    bias = (first.bias.double() + on_embedding @ embedding_layer.bias.double()).float()
    return _Folded(
        first.weight[:, :split].contiguous(),
        bias,
        model.state_encoder[0],
        folded,
        model.pred_decoder[2:],
    )


class _FoldedActions(NamedTuple):
    """The RSSM's action gates ``W_a (embed(segment) + D2 elu(D1 (dx, dy) + b1) + b2) + b_ih`` as
    ``table[segment] + folded elu(D1 (dx, dy) + b1)``: one matrix product per action where there were two."""

    table: torch.Tensor  # (n_segments, 3 d_rnn)
    hidden: torch.nn.Linear  # D1: (dx, dy) -> d_action
    folded: torch.Tensor  # (3 d_rnn, d_action): W_a @ D2


def _fold_actions(model: RSSM) -> _FoldedActions:
    w_action = model.gru.weight_ih[:, model.config.d_z :].double()
    second = model.displacement_encoder[2]
    bias = model.gru.bias_ih.double() + w_action @ second.bias.double()
    table = model.segment_embedding.weight.double() @ w_action.T + bias
    folded = w_action @ second.weight.double()
    return _FoldedActions(table.float(), model.displacement_encoder[0], folded.float())


def _gates(actions: _FoldedActions, moves: torch.Tensor, folded: torch.Tensor | None = None) -> torch.Tensor:
    """:meth:`RSSM.action_gates` of ``moves (..., 3)`` through the folded weights (``folded``: a
    copy of ``actions.folded`` in another dtype to run the product in; the result is float32)."""
    folded = actions.folded if folded is None else folded
    hidden = F.elu(actions.hidden(moves[..., 1:]))
    return actions.table[moves[..., 0].long()] + F.linear(hidden.to(folded.dtype), folded).float()


class _Weights:
    """fp16 copies of weight matrices padded to 16 columns, kept alive for the native kernel."""

    def __init__(self):
        self.tensors: list[torch.Tensor] = []

    def keep(self, tensor: torch.Tensor) -> int:
        self.tensors.append(tensor)
        return tensor.data_ptr()

    def linear(self, weight: torch.Tensor, bias: torch.Tensor | None = None) -> native.Linear:
        n_out, n_in = weight.shape
        if weight.abs().max() > torch.finfo(torch.float16).max:
            raise ValueError("a weight does not fit in fp16")
        padded = F.pad(weight.detach().float(), (0, -n_in % 16)).to(torch.float16).contiguous()
        b = self.keep(bias.detach().float().contiguous()) if bias is not None else None
        return native.Linear(self.keep(padded), b, n_out, n_in)

    def floats(self, tensor: torch.Tensor) -> int:
        return self.keep(tensor.detach().float().contiguous())


class RSSMFastPath:
    """Fast rollouts of an :class:`RSSM` or :class:`ResidualRSSM` (see the module docstring).

    ``threads`` is the kernel's thread count (default ``torch.get_num_threads()``);
    ``compile=False`` keeps large batches out of ``torch.compile``.
    """

    def __init__(self, model: RSSM, threads: int | None = None, compile: bool = True):
        self.model = model.eval()
        self.compile = compile
        self._compiled = None
        self.residual = isinstance(model, ResidualRSSM)
        self.threads = threads or torch.get_num_threads()
        device = next(model.parameters()).device
        self.dtype = fast_dtype(device)
        with torch.no_grad():
            self.actions = _fold_actions(model)
            self.folded = _fold(model) if self.residual else None
            self.library = native.load() if device.type == "cpu" else None
            if self.library is not None:
                self._structs = self._native_structs()
                self._gate_weight = self.actions.folded.to(self.dtype)

    @property
    def description(self) -> str:
        """Which path a batch-1 forecast takes, for logs and benchmarks."""
        if self.library is None:
            return "PyTorch (folded decoder)" if self.residual else "PyTorch"
        threads = min(self.threads, 2)
        chains = f"two chains on {threads} threads" if self.residual else f"one chain split over {threads} threads"
        return f"native fp16 kernel ({chains})"

    def _native_structs(self) -> tuple[native.LatentNet, native.StateNet | None]:
        model, c, w = self.model, self.model.config, _Weights()
        self._weights = w
        prior = [model.prior_net[0], model.prior_net[2], model.prior_net[4]]
        latent = native.LatentNet(
            c.d_rnn,
            c.d_z,
            w.linear(model.gru.weight_ih[:, : c.d_z]),
            w.linear(model.gru.weight_hh, model.gru.bias_hh),
            (native.Linear * 3)(
                w.linear(prior[0].weight, prior[0].bias),
                w.linear(prior[1].weight, prior[1].bias),
                w.linear(prior[2].weight[: c.d_z], prior[2].bias[: c.d_z]),
            ),
        )
        if not self.residual:
            return latent, None
        f = self.folded
        rest = f.rest
        state = native.StateNet(
            c.n_segments,
            c.n_modes,
            c.grasp_width,
            c.link_length,
            w.linear(f.pre_weight[:, : c.d_rnn], f.pre_bias),
            w.linear(f.pre_weight[:, c.d_rnn :]),
            w.linear(f.encoder.weight, f.encoder.bias),
            w.linear(f.folded),
            (native.Linear * 2)(w.linear(rest[0].weight, rest[0].bias), w.linear(rest[2].weight, rest[2].bias)),
            w.linear(rest[4].weight, rest[4].bias),
            w.floats(model.modes) if model.modes is not None else None,
        )
        return latent, state

    @torch.no_grad()
    def rollout(self, start: Latent | ResidualLatent, actions: torch.Tensor, steps: list[int] | None = None):
        """The model's ``rollout(start, actions)`` ``(B, H, D)``, at ``steps`` only when given."""
        batch = actions.shape[0]
        if batch == 1 and self.library is not None:
            return self._native(start, actions, steps)
        step = self._compiled_step if batch >= BF16_MIN_BATCH and self.compile else self._step
        # contiguous inputs: a compiled step is specialised on strides, which slices would vary
        h, z = start.h.contiguous(), start.z.contiguous()
        state = start.state.contiguous() if self.residual else None
        moves = actions.transpose(0, 1).contiguous()  # (H, B, 3): each step's moves contiguous
        hs, zs, states = [], [], []
        for t in range(actions.shape[1]):
            h, z, state = step(h, z, state, moves[t])
            hs.append(h)
            zs.append(z)
            states.append(state)
        if self.residual:
            return _select(torch.stack(states, dim=1), steps)
        with _autocast(self.dtype, actions.device, batch):
            hs, zs = _select(torch.stack(hs, dim=1), steps), _select(torch.stack(zs, dim=1), steps)
            return self.model.decode_pred(hs, zs).float()

    def _step(self, h: torch.Tensor, z: torch.Tensor, state: torch.Tensor | None, moves: torch.Tensor):
        """One batched step from ``h (B, d_rnn)``, ``z (B, d_z)``, the rope ``state (B, 3 L)``
        (RopeDreamer-Res; ``None`` for the RSSM) and ``moves (B, 3)``: the next ``h, z, state``.

        Matmuls in bf16 for large batches (:func:`_autocast`); h, z and the rope geometry in fp32.
        """
        model = self.model
        with _autocast(self.dtype, moves.device, moves.shape[0]):
            h = model.transition(Latent(h, z), _gates(self.actions, moves)).float()
            z = model.prior(h).mean.float()
            if state is None:
                return h, z, None
            f = self.folded
            pre = F.linear(torch.cat([h, z], dim=-1), f.pre_weight, f.pre_bias)
            change = f.rest(F.elu(pre + F.linear(F.elu(f.encoder(state)), f.folded))).float()
        return h, z, model.place(change, state, moves)

    def _compiled_step(self, *args):
        """:meth:`_step` through ``torch.compile`` (inductor, frozen weights; one compilation per
        batch size, seconds: ``Forecaster.warm_up`` does it at start-up); :meth:`_step` itself when
        compiling fails."""
        if not self.compile:  # it failed earlier in this rollout
            return self._step(*args)
        if self._compiled is None:
            self._compiled = torch.compile(self._step, dynamic=False, options={"freezing": True})
        try:
            return self._compiled(*args)
        except Exception as error:  # noqa: BLE001 - any compiler failure: the same step, uncompiled
            logging.getLogger(__name__).warning("torch.compile failed (%s); batched rollouts run eager", error)
            self.compile = False
            return self._step(*args)

    def _native(self, start, actions: torch.Tensor, steps: list[int] | None) -> torch.Tensor:
        # PyTorch on one thread throughout: an OpenMP pool thread spinning after a parallel product
        # takes the core the kernel's second thread needs (several times slower when it does)
        with _single_thread():
            return self._native_rollout(start, actions, steps)

    def _native_rollout(self, start, actions: torch.Tensor, steps: list[int] | None) -> torch.Tensor:
        c, (latent, state) = self.model.config, self._structs
        horizon = actions.shape[1]
        moves = actions[0].float().contiguous()
        segments = moves[:, 0]
        if not bool(((segments >= 0) & (segments < c.n_segments)).all()):
            raise ValueError(f"an action holds a segment outside 0..{c.n_segments - 1}")
        # the whole plan's gates in one product (bf16 where the hardware has fast bf16: its H rows
        # make it a matrix product)
        gates = _gates(self.actions, moves, self._gate_weight).contiguous()
        h0, z0 = start.h[0].float().contiguous(), start.z[0].float().contiguous()
        s0 = start.state[0].float().contiguous() if self.residual else None
        hs, zs = torch.empty(horizon, c.d_rnn), torch.empty(horizon, c.d_z)
        states = torch.empty(horizon, c.state_dim) if self.residual else None
        pointer = lambda t: None if t is None else t.data_ptr()  # noqa: E731
        self.library.rssm_rollout(
            ctypes.byref(latent),
            ctypes.byref(state) if state is not None else None,
            horizon,
            *map(pointer, (moves, gates, h0, z0, s0, hs, zs, states)),
            self.threads,
        )
        if self.residual:
            return _select(states[None], steps)
        return self.model.decode_pred(_select(hs[None], steps), _select(zs[None], steps))


@contextlib.contextmanager
def _single_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


class OneStepFastPath:
    """A one-step baseline's own rollout, under bf16 autocast where that was measured faster."""

    def __init__(self, model: torch.nn.Module, bf16: bool):
        self.model = model.eval()
        self.dtype = fast_dtype(next(model.parameters()).device) if bf16 else torch.float32
        bf16_fast = self.dtype == torch.bfloat16
        self.description = "PyTorch, bf16 autocast" if bf16_fast else "PyTorch fp32 (its eager rollout)"

    @torch.no_grad()
    def rollout(self, start, actions: torch.Tensor, steps: list[int] | None = None) -> torch.Tensor:
        with torch.autocast(actions.device.type, dtype=self.dtype, enabled=self.dtype != torch.float32):
            return _select(self.model.rollout(start, actions).float(), steps)


def fast_path(model: torch.nn.Module) -> RSSMFastPath | OneStepFastPath:
    """The fast path of ``model`` (any registered family)."""
    if isinstance(model, RSSM):
        return RSSMFastPath(model)
    # GA-Net: bf16 was no faster than fp32 and off by more than the accuracy budget; IN-BiLSTM:
    # much faster in bf16 (docs/speed.md, bench-model).
    return OneStepFastPath(model, bf16=isinstance(model, INBiLSTM))
