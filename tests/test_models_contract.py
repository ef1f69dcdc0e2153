"""One contract over every model family (RSSM, GA-Net, GA-Net / Quat, IN-BiLSTM): shapes,
determinism, prefix-consistent rollouts, gradients, checkpoint round trip, forecaster output."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropedreamer_core.models.checkpoint import load_checkpoint, save_checkpoint
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import MODEL_NAMES, build_model, model_config, paper_parameters, parameter_count
from ropedreamer_core.models.representation import to_vectors

SEGMENTS = 10
TINY = [
    "rssm-tiny",
    "rssm-det-tiny",
    "rssm-res-tiny",
    "ganet-tiny",
    "ganet-quat-tiny",
    "ganet-abs-tiny",
    "inbilstm-tiny",
]


def actions(batch: int, steps: int, generator: torch.Generator) -> torch.Tensor:
    segment = torch.randint(0, SEGMENTS, (batch, steps, 1), generator=generator).float()
    return torch.cat([segment, torch.randn(batch, steps, 2, generator=generator)], dim=-1)


def tiny(name: str, **overrides):
    torch.manual_seed(0)
    return build_model(model_config(name, n_segments=SEGMENTS, **overrides))


@pytest.mark.parametrize("name", TINY)
def test_observe_and_rollout_shapes_and_prefix_consistency(name):
    model = tiny(name).eval()
    g = torch.Generator().manual_seed(1)
    d = model.config.state_dim
    states, plan = torch.randn(3, 4, d, generator=g), actions(3, 6, g)
    with torch.no_grad():
        belief = model.observe(states, actions(3, 3, g)).last()
        full = model.rollout(belief, plan)
        head = model.rollout(belief, plan[:, :2])
        again = model.rollout(belief, plan)
    assert full.shape == (3, 6, d)
    assert torch.equal(full, again)  # eval rollouts are deterministic
    torch.testing.assert_close(head, full[:, :2], rtol=1e-5, atol=1e-5)  # step t does not see later actions
    assert not torch.allclose(full[:, 0], full[:, 1])  # the state moves between steps


@pytest.mark.parametrize("name", TINY)
def test_observe_rejects_a_wrong_number_of_actions(name):
    model = tiny(name)
    with pytest.raises(ValueError, match="4 states need 3 actions"):
        model.observe(torch.zeros(2, 4, model.config.state_dim), torch.zeros(2, 4, 3))


@pytest.mark.parametrize("name", TINY)
def test_loss_is_finite_and_reaches_every_parameter(name):
    model = tiny(name).train()
    g = torch.Generator().manual_seed(2)
    window = model.config.min_window + 3
    loss, parts = model.loss(torch.randn(4, window, model.config.state_dim, generator=g), actions(4, window - 1, g))
    loss.backward()
    assert np.isfinite(parts["loss"]) and parts["loss"] > 0 and parts["pred"] > 0
    missing = [n for n, p in model.named_parameters() if p.grad is None or not bool(p.grad.abs().sum() > 0)]
    assert not missing, f"no gradient reaches {missing}"


@pytest.mark.parametrize("name", TINY)
def test_loss_targets_are_the_states_the_plans_actions_lead_to(name):
    """States and actions tagged with their time index: every rollout step of the loss must be
    compared with the state its action produced (state t+1 after action t), not one later."""
    model = tiny(name).train()
    window = model.config.min_window + 3
    time = torch.arange(float(window))
    states = time[None, :, None].expand(2, window, model.config.state_dim).contiguous()  # state t holds t
    tagged = torch.stack([torch.zeros(window - 1), time[:-1], torch.zeros(window - 1)], dim=-1)
    plans, targets = [], []
    rollout = model.rollout

    def recording_rollout(start, plan):
        plans.append(plan)
        return rollout(start, plan)

    def recording_error(prediction, target):
        targets.append(target)
        return (prediction - target).square().mean(-1)

    model.rollout = recording_rollout
    model.loss(states, tagged.expand(2, window - 1, 3), error=recording_error)
    assert len(plans) == 1 and plans[0].shape[1] == model.config.pred_horizon
    target = next(t for t in targets if t.shape[:2] == plans[0].shape[:2])
    assert torch.equal(target[..., 0], plans[0][..., 1] + 1)  # action t (tagged t) -> state t + 1


@pytest.mark.parametrize("name", ["ganet-tiny", "inbilstm-tiny"])
def test_short_windows_are_refused(name):
    model = tiny(name)
    short = model.config.min_window - 1
    with pytest.raises(ValueError, match="shorter than pred_horizon"):
        model.loss(torch.zeros(1, short, model.config.state_dim), torch.zeros(1, short - 1, 3))


@pytest.mark.parametrize("name", ["ganet-tiny", "inbilstm-tiny"])
def test_baselines_learn_a_fixed_batch(name):
    """A one-step model can fit one batch of real-looking dynamics (a rope translated by the action)."""
    model = tiny(name, pred_horizon=2).train()
    g = torch.Generator().manual_seed(3)
    plan = actions(8, 5, g) * torch.tensor([1.0, 0.3, 0.3])
    base = torch.randn(8, 1, model.config.state_dim, generator=g)
    shift = torch.zeros(8, 5, model.config.state_dim)
    shift[..., 0::3], shift[..., 1::3] = plan[..., 1:2], plan[..., 2:3]  # every point moves by (dx, dy)
    states = torch.cat([base, base + shift.cumsum(1)], dim=1)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = None
    for _ in range(60):
        loss, parts = model.loss(states, plan)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        first = first or parts["loss"]
    assert parts["loss"] < 0.2 * first


@pytest.mark.parametrize("name", TINY)
def test_checkpoint_round_trip_gives_the_same_forecasts(name, tmp_path):
    model = tiny(name).eval()
    d = model.config.state_dim
    normalizer = Normalizer(torch.zeros(d), torch.ones(d), torch.full((2,), 0.05))
    save_checkpoint(
        tmp_path / "m.pt", name, model, ModelIO(model.config, normalizer), {"manifest_hash": "0" * 16}, {"epoch": 0}
    )
    loaded = load_checkpoint(tmp_path / "m.pt")
    assert type(loaded.model) is type(model) and loaded.model.config == model.config
    g = torch.Generator().manual_seed(4)
    states, plan = torch.randn(2, 3, d, generator=g), actions(2, 4, g)
    with torch.no_grad():
        expected = model.rollout(model.observe(states, plan[:, :2]).last(), plan)
        got = loaded.model.rollout(loaded.model.observe(states, plan[:, :2]).last(), plan)
    assert torch.equal(expected, got)


@pytest.mark.parametrize("name", ["rssm-tiny", "rssm-res-tiny", "ganet-quat-tiny", "ganet-tiny", "inbilstm-tiny"])
def test_forecaster_returns_world_points_and_only_chain_and_residual_keep_link_lengths(name, long_dataset_dir):
    from ropedreamer_core.data.dataset import load_dataset
    from ropedreamer_core.models.forecaster import Forecaster
    from ropedreamer_core.training.trainer import Split

    model = tiny(name, frame="canonical")
    dataset = load_dataset(long_dataset_dir)
    split = Split.of(dataset, "train")
    forecaster = Forecaster(model, ModelIO.fit(model.config, split.points, split.actions, 24))
    states, acts = dataset.subset("test")
    points = forecaster.predict(states[:, :5], acts[:, :4], acts[:, 4:9]).numpy()
    assert points.shape == (1, 5, SEGMENTS, 3)
    links = np.linalg.norm(np.diff(points, axis=-2), axis=-1) / dataset.link_length_m
    if model.config.representation == "chain" or name.startswith("rssm-res"):
        np.testing.assert_allclose(links, 1.0, atol=1e-4)
    else:
        assert np.abs(links - 1.0).max() > 1e-3  # nothing holds an untrained points model to the links
    # canonical frame: the forecast of a moved and turned table scene is the moved and turned forecast
    c, s = np.cos(0.7), np.sin(0.7)
    turn = lambda xy: xy @ np.array([[c, s], [-s, c]], dtype=np.float32)  # noqa: E731  (rotate by +0.7 rad)
    moved = np.concatenate([turn(states[..., :2]) + np.float32([0.3, -0.2]), states[..., 2:]], axis=-1)
    turned = np.concatenate([acts[..., :1], turn(acts[..., 1:])], axis=-1)
    again = forecaster.predict(moved[:, :5], turned[:, :4], turned[:, 4:9]).numpy()
    expected = np.concatenate([turn(points[..., :2]) + np.float32([0.3, -0.2]), points[..., 2:]], axis=-1)
    np.testing.assert_allclose(again, expected, atol=2e-5)
    _, frames = forecaster.forecast_poses(forecaster.observe(states[:, :5], acts[:, :4]), acts[:, 4:9])
    np.testing.assert_allclose(np.linalg.norm(frames.numpy(), axis=-1), 1.0, atol=1e-5)


@pytest.mark.slow
def test_paper_sizes_and_parameter_counts():
    """IN-BiLSTM matches table II within 1 %; GA-Net keeps table II's hyperparameters (its
    counts differ: the paper gives no layer layout) and grows with d_model and d_hidden."""
    for name in ("inbilstm-s", "inbilstm-m", "inbilstm-l"):
        count = parameter_count(build_model(model_config(name)))
        assert abs(count / paper_parameters(name) - 1) < 0.01, name
    ganet = {n: model_config(n) for n in MODEL_NAMES if n.startswith("ganet-") and "tiny" not in n}
    assert {(c.d_model, c.d_hidden, c.heads, c.layers) for c in ganet.values()} == {
        (144, 150, 12, 6), (288, 150, 12, 6), (432, 150, 12, 6), (720, 150, 12, 6),
        (432, 2048, 12, 6), (1440, 150, 12, 6)
    }  # fmt: skip
    assert ganet["ganet-quat-xs"].representation == "chain" and ganet["ganet-xs"].representation == "points"
    assert ganet["ganet-s"].delta and not ganet["ganet-abs-s"].delta
    counts = [
        parameter_count(build_model(ganet[n])) for n in ("ganet-xs", "ganet-s", "ganet-m", "ganet-l1", "ganet-xl")
    ]
    assert counts == sorted(counts)


def test_representations_of_a_rope_agree(long_dataset_dir):
    from ropedreamer_core.data.dataset import load_dataset
    from ropedreamer_core.models.representation import from_tokens, to_points, to_poses, to_tokens

    points = torch.from_numpy(load_dataset(long_dataset_dir).states[0, :4]).double()
    for kind in ("chain", "points"):
        vectors = to_vectors(points, kind)
        torch.testing.assert_close(from_tokens(to_tokens(vectors, kind), kind), vectors)
        torch.testing.assert_close(to_points(vectors, kind, 0.01), points, atol=1e-5, rtol=0)
        decoded, frames = to_poses(vectors, kind, 0.01)
        links = decoded[..., 1:, :] - decoded[..., :-1, :]
        w, x, y, z = frames.unbind(-1)  # +x axis of each frame = the link direction
        x_axis = torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], dim=-1)
        torch.testing.assert_close(x_axis, links / links.norm(dim=-1, keepdim=True), atol=1e-6, rtol=0)
    assert to_tokens(to_vectors(points, "chain"), "chain").shape == (4, SEGMENTS, 4)


def test_one_step_models_add_their_output_to_the_current_state():
    """With the decoder's last layer zeroed, a delta model predicts 'no change' and an absolute
    model predicts zeros; the belief is the last two observed states."""
    for delta in (True, False):
        model = tiny("ganet-tiny", delta=delta).eval()
        torch.nn.init.zeros_(model.decoder[-1].weight)
        torch.nn.init.zeros_(model.decoder[-1].bias)
        states = torch.randn(2, 3, model.config.state_dim)
        belief = model.observe(states, torch.zeros(2, 2, 3)).last()
        assert torch.equal(belief.previous, states[:, 1]) and torch.equal(belief.current, states[:, 2])
        with torch.no_grad():
            out = model.rollout(belief, torch.zeros(2, 3, 3))
        expected = states[:, 2:3].expand(-1, 3, -1) if delta else torch.zeros_like(out)
        torch.testing.assert_close(out, expected)


def test_segment_features_mark_the_grasped_segment_and_carry_velocity():
    model = tiny("inbilstm-tiny")
    previous, current = torch.zeros(1, 3 * SEGMENTS), torch.arange(3.0 * SEGMENTS)[None]
    features = model.segment_features(
        model.observe(torch.stack([previous, current], 1), torch.zeros(1, 1, 3)).last(),
        torch.tensor([[4.0, 0.5, -0.25]]),
    )
    assert features.shape == (1, SEGMENTS, model.features_per_segment)
    torch.testing.assert_close(features[0, :, 3:6], current.view(SEGMENTS, 3))  # velocity = current - 0
    assert features[0, :, 6].tolist() == [0, 0, 0, 0, 1, 0, 0, 0, 0, 0]
    assert torch.equal(features[0, :, 7:], torch.tensor([0.5, -0.25]).expand(SEGMENTS, 2))
