"""The RSSM: paper sizes, gradient flow, filtering and rollout semantics, the KL, overfitting."""

from __future__ import annotations

import pytest
import torch

from ropedreamer_core.models.forecaster import Forecaster
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import PAPER_PARAMETERS, model_config, parameter_count
from ropedreamer_core.models.rssm import RSSM, Gaussian, Latent

L = 10


def tiny(**overrides) -> RSSM:
    torch.manual_seed(0)
    return RSSM(model_config("rssm-tiny", n_segments=L, **overrides))


def random_batch(batch: int = 4, steps: int = 12, n_segments: int = L) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    states = torch.randn(batch, steps, 3 + 4 * (n_segments - 1), generator=g)
    segment = torch.randint(0, n_segments, (batch, steps - 1, 1), generator=g).float()
    return states, torch.cat([segment, torch.randn(batch, steps - 1, 2, generator=g)], dim=-1)


@pytest.mark.parametrize("name", ["rssm-s", "rssm-m", "rssm-l"])
def test_parameter_counts_are_within_10_percent_of_table_1(name):
    count = parameter_count(RSSM(model_config(name)))
    assert abs(count / PAPER_PARAMETERS[name] - 1) < 0.10


@pytest.mark.parametrize("stochastic", [True, False])
def test_gradients_reach_every_component_on_the_first_batch(stochastic):
    model = tiny(stochastic=stochastic).train()
    loss, parts = model.loss(*random_batch())
    loss.backward()
    for name in (
        "segment_embedding",
        "displacement_encoder",
        "state_encoder",
        "gru",
        "prior_net",
        "posterior_net",
        "recon_decoder",
        "pred_decoder",
    ):
        grads = [p.grad for p in getattr(model, name).parameters()]
        assert all(g is not None for g in grads), name
        assert sum(float(g.abs().sum()) for g in grads) > 0, name
    assert parts["loss"] == pytest.approx(parts["recon"] + parts["pred"] + parts["kl"], rel=1e-5)


def test_transition_is_exactly_the_gru_cell_on_z_and_the_encoded_action():
    model = tiny()
    states, actions = random_batch()
    latent = Latent(torch.randn(4, model.config.d_rnn), torch.randn(4, model.config.d_z))
    with torch.no_grad():
        ours = model.transition(latent, model.action_gates(actions[:, 0]))
        cell = model.gru(torch.cat([latent.z, model.encode_action(actions[:, 0])], dim=-1), latent.h)
    assert torch.allclose(ours, cell, atol=1e-6)


def test_batched_rollout_equals_each_plan_alone():
    model = tiny().eval()
    states, actions = random_batch(batch=3)
    with torch.no_grad():
        start = model.observe(states[:, :5], actions[:, :4]).last()
        batched = model.rollout(start, actions[:, 4:])
        for b in range(3):
            alone = model.rollout(Latent(start.h[b : b + 1], start.z[b : b + 1]), actions[b : b + 1, 4:])
            assert torch.allclose(batched[b : b + 1], alone, atol=1e-5)
    assert batched.shape == (3, 7, 3 + 4 * (L - 1))


def test_observing_in_two_chunks_equals_observing_at_once():
    model = tiny().eval()
    states, actions = random_batch()
    with torch.no_grad():
        whole = model.observe(states, actions)
        first = model.observe(states[:, :6], actions[:, :5])
        second = model.observe(states[:, 6:], actions[:, 5:], start=first.last())
    assert torch.allclose(torch.cat([first.h, second.h], dim=1), whole.h, atol=1e-6)
    with pytest.raises(ValueError, match="need 11 actions"):
        model.observe(states, actions[:, :-1])


def test_kl_matches_torch_distributions_and_vanishes_for_equal_gaussians():
    model = tiny()
    g = torch.Generator().manual_seed(2)
    q = Gaussian(torch.randn(5, 16, generator=g), torch.rand(5, 16, generator=g) + 0.1)
    p = Gaussian(torch.randn(5, 16, generator=g), torch.rand(5, 16, generator=g) + 0.1)
    reference = torch.distributions.kl_divergence(
        torch.distributions.Normal(q.mean, q.std), torch.distributions.Normal(p.mean, p.std)
    ).sum(-1)
    assert torch.allclose(model.kl(q, p), reference, rtol=1e-5)
    assert torch.allclose(model.kl(q, q), torch.zeros(5), atol=1e-6)
    deterministic = tiny(stochastic=False)
    assert torch.allclose(deterministic.kl(q, p), 0.5 * (q.mean - p.mean).square().sum(-1))


def test_sampling_only_in_training_mode_and_never_in_the_ablation():
    states, actions = random_batch()
    model = tiny().train()
    assert not torch.equal(model.observe(states, actions).z, model.observe(states, actions).z)
    model.eval()
    assert torch.equal(model.observe(states, actions).z, model.observe(states, actions).z)
    ablation = tiny(stochastic=False).train()
    assert torch.equal(ablation.observe(states, actions).z, ablation.observe(states, actions).z)


@pytest.mark.slow
def test_the_loss_scores_reconstructions_and_predictions_against_the_targets_given():
    model = tiny().eval()  # eval: no sampling, so the losses compare exactly
    states, actions = random_batch(batch=2, steps=12)
    clean = states + 0.5  # another "truth" than the observed states
    _, default = model.loss(states, actions)
    _, same = model.loss(states, actions, targets=states)
    _, other = model.loss(states, actions, targets=clean)
    assert same == default
    assert other["recon"] != default["recon"] and other["pred"] != default["pred"]
    assert other["kl"] == default["kl"]  # the posterior still filters the observed states


def test_tiny_model_overfits_a_tiny_batch():
    model = tiny().train()
    states, actions = random_batch(batch=2, steps=12)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = None
    for _ in range(300):
        loss, parts = model.loss(states, actions)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        first = first or parts
    # random targets of unit variance: recon + pred start near 0.5 * D each
    assert parts["recon"] < first["recon"] / 20
    assert parts["pred"] < first["pred"] / 5


def make_forecaster() -> Forecaster:
    states, actions = random_batch()
    normalizer = Normalizer(
        state_mean=torch.zeros(states.shape[-1]),
        state_std=torch.ones(states.shape[-1]),
        action_std=torch.full((2,), 0.05),
    )
    model = tiny()
    return Forecaster(model, ModelIO(model.config, normalizer))


def test_forecast_gives_ropes_of_exact_link_length_and_checks_inputs():
    forecaster = make_forecaster()
    points = torch.cumsum(torch.full((2, 5, L, 3), 0.01 / 3**0.5), dim=2)
    history = torch.tensor([[3.0, 0.05, 0.0]]).expand(2, 4, 3)
    plan = torch.tensor([[3.0, 0.0, -0.05]]).expand(2, 6, 3)
    forecast = forecaster.predict(points, history, plan)
    assert forecast.shape == (2, 6, L, 3)
    links = torch.linalg.vector_norm(forecast[..., 1:, :] - forecast[..., :-1, :], dim=-1)
    assert torch.allclose(links, torch.full_like(links, 0.01), rtol=1e-4)
    with pytest.raises(ValueError, match="ropes of 10 points"):
        forecaster.predict(points[..., :9, :], history, plan)
    with pytest.raises(ValueError, match=r"integers in \[0, 9\]"):
        forecaster.predict(points, history, plan + torch.tensor([10.0, 0, 0]))
