"""GA-Net baseline (Gu et al. 2025, as described in section V of the RopeDreamer paper).

Per step, from the previous and current state and the action (one-step model,
:mod:`ropedreamer_core.models.one_step`):

1. particle encoder: an MLP per segment over its features, plus a learned embedding of the
   segment's index along the rope -> tokens ``(B, L, d_model)``;
2. local interaction effects: an MLP over each pair of neighbouring tokens, summed into both
   ends ("GNN over neighbouring particles");
3. a Transformer encoder over the L tokens (``layers`` layers, ``heads`` heads, feed-forward width
   ``d_hidden``, pre-norm) propagates the effects along the rope;
4. attention network: a query made from the grasped segment's token and the action's (dx, dy)
   attends over all tokens; the resulting action effect is given to every segment;
5. a per-segment decoder MLP over ``[token, action effect]`` predicts each segment's change.

Sizes follow table II of the paper (d_model, d_hidden, heads 12, layers 6). The paper does not
give the layer layout; see ``ropedreamer params`` for the counts beside the paper's.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from ropedreamer_core.models.layers import mlp
from ropedreamer_core.models.one_step import History, OneStepConfig, OneStepModel
from ropedreamer_core.models.representation import token_size


@dataclasses.dataclass(frozen=True)
class GANetConfig(OneStepConfig):
    """GA-Net sizes (table II of the paper); ``representation="chain"`` is the XS / Quat ablation."""

    d_model: int = 288
    d_hidden: int = 150
    heads: int = 12
    layers: int = 6

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.d_model % self.heads:
            raise ValueError(f"d_model ({self.d_model}) must be a multiple of heads ({self.heads})")


class GANet(OneStepModel):
    """Transformer encoder + attention network over rope segments, one step at a time."""

    def __init__(self, config: GANetConfig):
        super().__init__()
        self.config = c = config
        self.particle_encoder = mlp(self.features_per_segment, c.d_hidden, c.d_model, n_hidden=1)
        self.segment_embedding = nn.Embedding(c.n_segments, c.d_model)
        self.interaction = mlp(2 * c.d_model, c.d_hidden, c.d_model, n_hidden=1)
        layer = nn.TransformerEncoderLayer(
            c.d_model, c.heads, c.d_hidden, dropout=0.0, batch_first=True, norm_first=True
        )
        self.transformer = nn.TransformerEncoder(
            layer, c.layers, norm=nn.LayerNorm(c.d_model), enable_nested_tensor=False
        )
        self.action_encoder = mlp(2, c.d_hidden, c.d_model, n_hidden=1)
        self.attention = nn.MultiheadAttention(c.d_model, c.heads, batch_first=True)
        self.decoder = mlp(2 * c.d_model, c.d_hidden, token_size(c.representation), n_hidden=1)

    def segment_update(self, history: History, action: torch.Tensor) -> torch.Tensor:
        tokens = self.particle_encoder(self.segment_features(history, action)) + self.segment_embedding.weight
        # neighbour effects, (B, L-1, d_model) per link, added to both of its segments
        effects = self.interaction(torch.cat([tokens[:, :-1], tokens[:, 1:]], dim=-1))
        zero = effects.new_zeros(effects.shape[0], 1, effects.shape[2])
        tokens = tokens + torch.cat([effects, zero], dim=1) + torch.cat([zero, effects], dim=1)
        tokens = self.transformer(tokens)
        grasped = tokens[torch.arange(tokens.shape[0], device=tokens.device), action[:, 0].long()]
        query = (grasped + self.action_encoder(action[:, 1:])).unsqueeze(1)  # (B, 1, d_model)
        effect, _ = self.attention(query, tokens, tokens, need_weights=False)
        return self.decoder(torch.cat([tokens, effect.expand_as(tokens)], dim=-1))
