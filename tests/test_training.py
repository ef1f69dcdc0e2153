"""Training runs and checkpoints: files, resume equals an uninterrupted run, refusals."""

from __future__ import annotations

import csv
import dataclasses

import pytest
import torch

from ropedreamer_core.cli import main
from ropedreamer_core.models.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from ropedreamer_core.models.io import ModelIO
from ropedreamer_core.models.normalization import Normalizer
from ropedreamer_core.models.registry import model_config
from ropedreamer_core.models.rssm import RSSM
from ropedreamer_core.training.trainer import TrainConfig, train

TINY = TrainConfig(model="rssm-tiny", epochs=3, batch_size=2, window=12, lr=1e-3, pred_horizon=4)


def metrics_rows(run) -> list[dict]:
    with open(run / "metrics.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_resumed_run_continues_at_the_next_epoch_and_matches_an_uninterrupted_one(tiny_dataset_dir, tmp_path):
    straight = train(tiny_dataset_dir, tmp_path / "straight", TINY)
    assert straight["epoch"] == 3 and straight["finished"] == "reached 3 epochs"

    killed = train(tiny_dataset_dir, tmp_path / "resumed", dataclasses.replace(TINY, epochs=2))
    assert killed["epoch"] == 2 and len(metrics_rows(tmp_path / "resumed")) == 2
    resumed = train(tiny_dataset_dir, tmp_path / "resumed", TINY)
    assert [row["epoch"] for row in metrics_rows(tmp_path / "resumed")] == ["1", "2", "3"]
    assert [h["train_loss"] for h in resumed["history"]] == [h["train_loss"] for h in straight["history"]]
    a = torch.load(tmp_path / "straight" / "last.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "resumed" / "last.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    # a finished run is not trained again
    again = train(tiny_dataset_dir, tmp_path / "resumed", TINY)
    assert again["epoch"] == 3 and len(metrics_rows(tmp_path / "resumed")) == 3


def test_best_checkpoint_is_the_best_validation_epoch_and_loads_for_inference(tiny_dataset_dir, tmp_path):
    record = train(tiny_dataset_dir, tmp_path / "run", dataclasses.replace(TINY, epochs=4))
    best = load_checkpoint(tmp_path / "run" / "best.pt")
    best_epoch = min(record["history"], key=lambda row: row["val_loss"])["epoch"]
    assert best.training["epoch"] == best_epoch
    assert best.name == "rssm-tiny" and best.model.config.n_segments == 10
    assert len(best.data["manifest_hash"]) == 16
    best.check_rope(10, 0.01)
    with pytest.raises(CheckpointError, match="rope of 10 segments of 10 mm, not 70 segments"):
        best.check_rope(70, 0.01)


def test_resume_refuses_other_settings(tiny_dataset_dir, tmp_path):
    train(tiny_dataset_dir, tmp_path / "run", dataclasses.replace(TINY, epochs=1))
    with pytest.raises(ValueError, match=r"other settings \(lr\)"):
        train(tiny_dataset_dir, tmp_path / "run", dataclasses.replace(TINY, lr=5e-4))


def test_positions_loss_space_trains(tiny_dataset_dir, tmp_path):
    record = train(tiny_dataset_dir, tmp_path / "run", dataclasses.replace(TINY, epochs=2, loss_space="positions"))
    assert record["history"][-1]["train_loss"] > 0
    assert load_checkpoint(tmp_path / "run" / "best.pt").model.config.loss_space == "positions"


def saved_model(path) -> tuple[RSSM, Normalizer]:
    torch.manual_seed(0)
    model = RSSM(model_config("rssm-tiny", n_segments=10)).eval()
    d = model.config.state_dim
    normalizer = Normalizer(torch.randn(d), torch.rand(d) + 0.5, torch.tensor([0.05, 0.04]))
    save_checkpoint(
        path, "rssm-tiny", model, ModelIO(model.config, normalizer), {"manifest_hash": "0" * 16}, {"epoch": 1}
    )
    return model, normalizer


def test_save_load_round_trip_gives_identical_forecasts(tmp_path):
    from ropedreamer_core.models.forecaster import Forecaster

    model, normalizer = saved_model(tmp_path / "m.pt")
    loaded = load_checkpoint(tmp_path / "m.pt").forecaster()
    points = torch.cumsum(torch.full((3, 5, 10, 3), 0.01 / 3**0.5), dim=2)
    history = torch.tensor([[2.0, 0.05, 0.0]]).expand(3, 4, 3)
    plan = torch.tensor([[2.0, 0.0, 0.05]]).expand(3, 7, 3)
    assert torch.equal(
        loaded.predict(points, history, plan),
        Forecaster(model, ModelIO(model.config, normalizer)).predict(points, history, plan),
    )


def test_unusable_checkpoint_files_are_refused_with_one_line(tmp_path):
    saved_model(tmp_path / "m.pt")
    payload = (tmp_path / "m.pt").read_bytes()
    (tmp_path / "truncated.pt").write_bytes(payload[: len(payload) // 2])
    (tmp_path / "text.pt").write_text("not a checkpoint\n")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    wrong_shape = torch.load(tmp_path / "m.pt", weights_only=True)
    wrong_shape["config"]["d_rnn"] = 64
    torch.save(wrong_shape, tmp_path / "shape.pt")
    cases = {
        "missing.pt": "does not exist",
        "truncated.pt": "not a readable checkpoint",
        "text.pt": "not a readable checkpoint",
        "other.pt": "not a RopeDreamer checkpoint",
        "shape.pt": "weights do not fit its config",
    }
    for name, message in cases.items():
        with pytest.raises(CheckpointError, match=message) as error:
            load_checkpoint(tmp_path / name)
        assert "\n" not in str(error.value) and name in str(error.value)


UNPICKLED = []


def _record_unpickling() -> str:
    UNPICKLED.append(True)
    return "ran"


class RunsCodeWhenUnpickled:
    """Pickled as a call of :func:`_record_unpickling`: loading it runs that code."""

    def __reduce__(self):
        return (_record_unpickling, ())


def test_a_checkpoint_holding_a_pickled_object_is_refused_without_running_it(tmp_path):
    saved_model(tmp_path / "m.pt")
    payload = torch.load(tmp_path / "m.pt", weights_only=True)
    payload["data"]["note"] = RunsCodeWhenUnpickled()  # otherwise a valid checkpoint
    torch.save(payload, tmp_path / "pickled.pt")
    with pytest.raises(CheckpointError, match="pickled.pt is not a readable checkpoint"):
        load_checkpoint(tmp_path / "pickled.pt")
    assert UNPICKLED == []


def test_cli_train_writes_a_run(tiny_dataset_dir, tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["train", "--data", str(tiny_dataset_dir), "--model", "rssm-tiny", "--out", str(out), "--epochs", "1"]
    assert main(args + ["--window", "12", "--batch-size", "2", "--pred-horizon", "4"]) == 0
    assert "best validation loss" in capsys.readouterr().out
    assert {p.name for p in out.iterdir()} >= {"best.pt", "last.pt", "metrics.csv", "loss_curves.png"}
    assert main(args + ["--window", "500"]) == 1
    assert "longer than the trajectories (21 states)" in capsys.readouterr().err
    picked = ["--epochs", "2", "--select-on", "forecast", "--out", str(tmp_path / "by_forecast")]
    assert main(args + ["--window", "12", "--batch-size", "2", "--pred-horizon", "4", *picked]) == 0
    history = metrics_rows(tmp_path / "by_forecast")
    best = min(history, key=lambda row: float(row["val_forecast_mm"]))
    said = f"best validation forecast {float(best['val_forecast_mm']):.2f} mm at epoch {best['epoch']} (best.pt)"
    assert said in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ganet-tiny", "ganet-quat-tiny", "inbilstm-tiny"])
def test_baselines_train_through_the_same_trainer_and_checkpoint_format(name, tiny_dataset_dir, tmp_path):
    record = train(tiny_dataset_dir, tmp_path / "run", dataclasses.replace(TINY, model=name, epochs=2))
    rows = metrics_rows(tmp_path / "run")
    assert [r["epoch"] for r in rows] == ["1", "2"] and "train_pred" in rows[0] and "train_kl" not in rows[0]
    best = load_checkpoint(tmp_path / "run" / "best.pt")
    assert best.name == name and type(best.model).__name__ in ("GANet", "INBiLSTM")
    assert torch.load(tmp_path / "run" / "best.pt", weights_only=True)["kind"] == name.split("-")[0]
    assert best.model.config.frame == "canonical" and best.model.config.loss_space == "positions"
    assert record["finished"] == "reached 2 epochs"


def test_one_step_models_need_a_window_two_longer_than_the_horizon(tiny_dataset_dir, tmp_path):
    with pytest.raises(ValueError, match="needs windows of at least 6 states"):
        train(tiny_dataset_dir, tmp_path / "run", dataclasses.replace(TINY, model="ganet-tiny", window=5))


@pytest.mark.slow
def test_time_budget_stops_before_an_epoch_that_would_overrun(tiny_dataset_dir, tmp_path):
    budget = dataclasses.replace(TINY, epochs=50, max_minutes=1e-6)  # less than any epoch takes
    record = train(tiny_dataset_dir, tmp_path / "run", budget)
    assert record["epoch"] == 1 and record["finished"] == "time budget of 1e-06 min spent after epoch 1"
    assert record["history"][0]["epoch_seconds"] >= record["history"][0]["seconds"] > 0
    # the same command again does not train on: the budget is still spent
    again = train(tiny_dataset_dir, tmp_path / "run", budget)
    assert again["epoch"] == 1 and len(metrics_rows(tmp_path / "run")) == 1
    # raising the budget on the same run directory goes on where it stopped
    more = train(tiny_dataset_dir, tmp_path / "run", dataclasses.replace(budget, epochs=3, max_minutes=0.0))
    assert more["epoch"] == 3 and more["finished"] == "reached 3 epochs"


def test_budget_is_spent_when_another_epoch_of_the_same_length_would_overrun():
    from ropedreamer_core.training.trainer import _budget_spent

    history = [{"seconds": 40.0, "epoch_seconds": 50.0}]
    assert _budget_spent(history, 1.0)  # 50 s spent, the next ~50 s would end at 100 s > 60 s
    assert not _budget_spent(history, 2.0)  # 100 s <= 120 s: one more epoch fits
    assert not _budget_spent(history, 0.0) and not _budget_spent([], 1.0)  # no budget, nothing run yet
    assert _budget_spent([{"seconds": 40.0}], 1.2)  # older histories without epoch_seconds: 80 s > 72 s


@pytest.mark.slow
def test_fine_tuning_starts_from_the_checkpoint_and_keeps_its_normalisation(
    tiny_dataset_dir, long_dataset_dir, tmp_path
):
    train(tiny_dataset_dir, tmp_path / "base", dataclasses.replace(TINY, epochs=1))
    source = load_checkpoint(tmp_path / "base" / "best.pt")
    still = dataclasses.replace(TINY, epochs=1, lr=1e-12, init=str(tmp_path / "base" / "best.pt"))
    train(long_dataset_dir, tmp_path / "tuned", still)  # other data, a step too small to move
    tuned = load_checkpoint(tmp_path / "tuned" / "best.pt")
    gap = max(
        (a - b).abs().max().item()
        for a, b in zip(source.model.state_dict().values(), tuned.model.state_dict().values())
    )
    assert gap < 1e-8
    assert torch.equal(tuned.io.normalizer.state_std, source.io.normalizer.state_std)
    train(long_dataset_dir, tmp_path / "scratch", dataclasses.replace(still, init=""))
    fresh = load_checkpoint(tmp_path / "scratch" / "best.pt")
    assert (
        max(
            (a - b).abs().max().item()
            for a, b in zip(source.model.state_dict().values(), fresh.model.state_dict().values())
        )
        > 1e-3
    )
    with pytest.raises(ValueError, match="holds rssm-tiny, not ganet-tiny"):
        train(long_dataset_dir, tmp_path / "other", dataclasses.replace(still, model="ganet-tiny", window=12))
    with pytest.raises(ValueError, match="does not exist"):
        train(long_dataset_dir, tmp_path / "missing", dataclasses.replace(still, init=str(tmp_path / "nothing.pt")))


def test_train_trajectories_limits_the_training_split(tiny_dataset_dir, tmp_path):
    totals = {}
    for n in (1, 3):
        seen = []
        train(
            tiny_dataset_dir,
            tmp_path / f"n{n}",
            dataclasses.replace(TINY, epochs=1, batch_size=1, train_trajectories=n),
            progress=lambda d, t, _: seen.append(t),
        )
        totals[n] = seen[-1]
    assert totals[3] == 3 * totals[1]  # one window (= one batch of 1) per trajectory at these sizes
    with pytest.raises(ValueError, match="has 3 training trajectories, fewer than 4"):
        train(tiny_dataset_dir, tmp_path / "n4", dataclasses.replace(TINY, train_trajectories=4))


def test_cosine_schedule_warms_up_then_decays_to_a_tenth():
    config = TrainConfig(lr=1e-3, lr_schedule="cosine", warmup_steps=10)
    rates = [config.learning_rate(step, 110) for step in range(110)]
    assert rates[0] == pytest.approx(1e-4) and rates[9] == pytest.approx(1e-3)
    assert (
        rates[10] == pytest.approx(1e-3)
        and rates[60] == pytest.approx(0.55e-3)
        and rates[-1] == pytest.approx(1e-4, rel=1e-2)
    )
    assert all(a >= b for a, b in zip(rates[10:], rates[11:]))
    assert TrainConfig(lr=1e-3).learning_rate(50, 110) == 1e-3
    with pytest.raises(ValueError, match="lr_schedule"):
        TrainConfig(lr_schedule="linear")


@pytest.mark.slow
def test_reversal_augmentation_is_deterministic_and_resumes_runs_saved_before_it(tiny_dataset_dir, tmp_path):
    one_epoch = dataclasses.replace(TINY, epochs=1, window=8, seed=2)  # 4 of its 6 windows reversed
    plain = train(tiny_dataset_dir, tmp_path / "plain", one_epoch)["history"][0]["train_loss"]
    reversed_runs = [
        train(tiny_dataset_dir, tmp_path / f"reversed{i}", dataclasses.replace(one_epoch, reverse=True))
        for i in range(2)
    ]
    assert reversed_runs[0]["history"][0]["train_loss"] == reversed_runs[1]["history"][0]["train_loss"]
    assert reversed_runs[0]["history"][0]["train_loss"] != plain  # other windows were trained on
    # a run saved before the setting existed resumes (its absence reads as off), and is refused with it on
    last = tmp_path / "plain" / "last.pt"
    payload = torch.load(last, weights_only=True)
    del payload["training"]["config"]["reverse"]
    torch.save(payload, last)
    with pytest.raises(ValueError, match=r"other settings \(reverse\)"):
        train(tiny_dataset_dir, tmp_path / "plain", dataclasses.replace(one_epoch, epochs=2, reverse=True))
    assert train(tiny_dataset_dir, tmp_path / "plain", dataclasses.replace(one_epoch, epochs=2))["epoch"] == 2


def test_replay_adds_the_replay_datasets_trajectories_cut_to_the_datas_length(
    tiny_dataset_dir, long_dataset_dir, tmp_path
):
    from ropedreamer_core.data.dataset import load_dataset
    from ropedreamer_core.training.trainer import Split, _with_replay

    own = Split.of(load_dataset(tiny_dataset_dir), "train")  # 3 trajectories of 20 actions
    config = dataclasses.replace(TINY, replay=str(long_dataset_dir), replay_trajectories=2)
    mixed = _with_replay(own, config, 10, 0.01)
    replay = load_dataset(long_dataset_dir)  # 3 trajectories of 60 actions: 3 pieces each
    assert mixed.points.shape == (3 + 2 * 3, 21, 10, 3) and mixed.actions.shape == (9, 20, 3)
    assert torch.equal(mixed.points[:3], own.points)
    assert torch.equal(mixed.points[3 + 2], torch.from_numpy(replay.states[0, 20:41]))  # piece 1 of trajectory 0
    assert torch.equal(mixed.actions[3 + 1], torch.from_numpy(replay.actions[1, 0:20]))  # piece 0 of trajectory 1
    batches = {}
    for n in (0, 1):
        seen = []
        train(
            tiny_dataset_dir,
            tmp_path / f"replay{n}",
            dataclasses.replace(
                TINY, epochs=1, batch_size=1, replay=str(long_dataset_dir) if n else "", replay_trajectories=1
            ),
            progress=lambda d, t, _: seen.append(t),
        )
        batches[n] = seen[-1]
    assert batches[1] == batches[0] + 3  # one window per 20-action trajectory, three pieces replayed
    with pytest.raises(ValueError, match="trajectories of 20 actions, fewer than the data's 60"):
        train(long_dataset_dir, tmp_path / "short", dataclasses.replace(TINY, replay=str(tiny_dataset_dir)))


def test_train_parts_trains_the_named_parts_and_freezes_the_others(tiny_dataset_dir, tmp_path):
    config = dataclasses.replace(TINY, epochs=1, train_parts="gru, prior_net")
    train(tiny_dataset_dir, tmp_path / "scratch", dataclasses.replace(TINY, epochs=1))
    start = load_checkpoint(tmp_path / "scratch" / "last.pt").model
    tuned = dataclasses.replace(config, init=str(tmp_path / "scratch" / "last.pt"))
    train(tiny_dataset_dir, tmp_path / "tuned", tuned)
    after = load_checkpoint(tmp_path / "tuned" / "last.pt").model
    changed = {
        name.split(".")[0]
        for (name, a), b in zip(start.state_dict().items(), after.state_dict().values())
        if not torch.equal(a, b)
    }
    assert changed == {"gru", "prior_net"}
    with pytest.raises(ValueError, match="--train-parts 'gru,decoder': RSSM has the parts .*recon_decoder"):
        train(tiny_dataset_dir, tmp_path / "bad", dataclasses.replace(TINY, train_parts="gru,decoder"))


def test_the_adapt_preset_fine_tunes_with_small_batches_and_a_small_constant_lr(tiny_dataset_dir, tmp_path, capsys):
    train(tiny_dataset_dir, tmp_path / "base", dataclasses.replace(TINY, epochs=1))
    out = tmp_path / "adapted"
    args = ["train", "--data", str(tiny_dataset_dir), "--model", "rssm-tiny", "--out", str(out), "--preset", "adapt"]
    args += ["--init", str(tmp_path / "base" / "best.pt"), "--window", "12", "--pred-horizon", "4", "--epochs", "2"]
    assert main(args) == 0
    saved = load_checkpoint(out / "last.pt").training["config"]
    assert (saved["lr"], saved["lr_schedule"], saved["batch_size"], saved["mirror"]) == (1e-5, "constant", 16, True)
    assert (saved["epochs"], saved["patience"], saved["max_minutes"]) == (2, 15, 10.0)  # a flag overrides it
    assert saved["select_on"] == "forecast" and "val_forecast_mm" in metrics_rows(out)[0]
    assert len(metrics_rows(out)) == 2


def test_observation_noise_reaches_the_inputs_only_and_the_targets_stay_clean(tiny_dataset_dir):
    import numpy as np

    from ropedreamer_core.data.dataset import load_dataset
    from ropedreamer_core.denoise import fit_chains
    from ropedreamer_core.training.trainer import Split, window_inputs

    split = Split.of(load_dataset(tiny_dataset_dir), "train")
    config = model_config("rssm-tiny", n_segments=split.points.shape[2])
    io = ModelIO.fit(config, split.points, split.actions, 8)
    rows = np.array([[0, 0], [1, 2]])
    clean = window_inputs(io, split, rows, 8)
    noise = 0.004 * np.random.default_rng(0).standard_normal((2, 8, *split.points.shape[2:]))
    noisy = window_inputs(io, split, rows, 8, noise=noise)
    assert clean.targets is None and noisy.targets.shape == clean.states.shape
    assert not torch.allclose(noisy.states, clean.states)  # the model observes noisy (smoothed) ropes
    # the targets are the clean ropes, in the frame the (smoothed) noisy first rope set
    points = torch.stack([split.points[t, k : k + 8] for t, k in rows])
    frame = io.frame(fit_chains(points + torch.from_numpy(noise).to(points), config.link_length_m)[:, 0])
    torch.testing.assert_close(noisy.targets, io.encode_states(points, frame))


@pytest.mark.slow
def test_noise_augmented_training_is_deterministic_and_refused_for_one_step_models(tiny_dataset_dir, tmp_path):
    noisy = dataclasses.replace(TINY, epochs=1, window=8, seed=2, observation_noise_mm=3.0)
    runs = [train(tiny_dataset_dir, tmp_path / f"noisy{i}", noisy)["history"][0]["train_loss"] for i in range(2)]
    plain = train(tiny_dataset_dir, tmp_path / "plain", dataclasses.replace(noisy, observation_noise_mm=0.0))
    assert runs[0] == runs[1] != plain["history"][0]["train_loss"]
    with pytest.raises(ValueError, match="observation_noise_mm: ganet-tiny has no loss on clean targets"):
        train(tiny_dataset_dir, tmp_path / "ganet", dataclasses.replace(noisy, model="ganet-tiny", window=10))


def test_selecting_on_forecasts_keeps_the_epoch_with_the_best_validation_open_loop_rmse(tiny_dataset_dir, tmp_path):
    from ropedreamer_core.data.dataset import load_dataset
    from ropedreamer_core.evaluation.open_loop import mean_forecast_rmse_mm
    from ropedreamer_core.models.forecaster import Forecaster

    config = dataclasses.replace(TINY, epochs=4, select_on="forecast")
    record = train(tiny_dataset_dir, tmp_path / "run", config)
    forecasts = [row["val_forecast_mm"] for row in record["history"]]
    assert len(set(forecasts)) == 4  # one figure per epoch, and they differ
    best = load_checkpoint(tmp_path / "run" / "best.pt")
    assert best.training["epoch"] == 1 + forecasts.index(min(forecasts)) and record["best_val"] == min(forecasts)
    states, actions = load_dataset(tiny_dataset_dir).subset("val")
    assert mean_forecast_rmse_mm(Forecaster(best.model, best.io), states, actions) == pytest.approx(min(forecasts))
    killed = train(tiny_dataset_dir, tmp_path / "resumed", dataclasses.replace(config, epochs=2))
    resumed = train(tiny_dataset_dir, tmp_path / "resumed", config)  # the best so far is in millimetres too
    assert killed["epoch"] == 2 and [row["val_forecast_mm"] for row in resumed["history"]] == forecasts
    assert load_checkpoint(tmp_path / "resumed" / "best.pt").training["epoch"] == best.training["epoch"]
    with pytest.raises(ValueError, match=r"other settings \(select_on\)"):
        train(tiny_dataset_dir, tmp_path / "resumed", dataclasses.replace(config, select_on="loss", epochs=5))
    assert [row["val_loss"] for row in record["history"]] == [
        row["val_loss"]
        for row in train(tiny_dataset_dir, tmp_path / "by_loss", dataclasses.replace(TINY, epochs=4))["history"]
    ]  # selecting differently trains the same weights


def test_fine_tuning_keeps_the_starting_weights_as_best_until_an_epoch_beats_them(tiny_dataset_dir, tmp_path, capsys):
    train(tiny_dataset_dir, tmp_path / "base", dataclasses.replace(TINY, epochs=2))
    start = load_checkpoint(tmp_path / "base" / "best.pt")
    wild = ["--window", "12", "--batch-size", "2", "--pred-horizon", "4", "--epochs", "2", "--lr", "0.3"]
    args = [
        "train",
        "--data",
        str(tiny_dataset_dir),
        "--model",
        "rssm-tiny",
        "--init",
        str(tmp_path / "base" / "best.pt"),
    ]
    assert main([*args, *wild, "--select-on", "forecast", "--out", str(tmp_path / "wild")]) == 0
    said = capsys.readouterr().out
    record = torch.load(tmp_path / "wild" / "last.pt", weights_only=True)["training"]
    assert all(row["val_forecast_mm"] > record["initial_val"] for row in record["history"])  # lr 0.3 ruins it
    assert "no epoch beat the starting checkpoint's validation forecast" in said
    kept = load_checkpoint(tmp_path / "wild" / "best.pt")
    assert kept.training["epoch"] == 0
    assert all(torch.equal(a, b) for a, b in zip(start.model.state_dict().values(), kept.model.state_dict().values()))
    gentle = dataclasses.replace(TINY, epochs=2, lr=1e-3, init=str(tmp_path / "base" / "best.pt"))
    tuned = train(tiny_dataset_dir, tmp_path / "gentle", gentle)
    losses = [row["val_loss"] for row in tuned["history"]]
    assert losses[0] > tuned["initial_val"] > losses[1]  # worse, then better than the start
    assert load_checkpoint(tmp_path / "gentle" / "best.pt").training["epoch"] == 2
