"""``torchrun`` data-parallel training: one DDP step equals one single-process step on the whole
batch; a real 2-process run writes the usual run directory and resumes; clear refusals."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from ropedreamer_core.cli import main
from ropedreamer_core.models.checkpoint import load_checkpoint
from ropedreamer_core.training.distributed import Ranks

pytestmark = pytest.mark.slow  # simulation, training or several processes per test (make test-fast leaves them out)

HELPER = Path(__file__).parent / "helpers" / "ddp_step.py"
TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2"]
TRAIN = ["-m", "ropedreamer_core", "train", "--model", "rssm-res-tiny", "--batch-size", "4", "--window", "10"]
TRAIN += ["--pred-horizon", "4", "--lr", "1e-3", "--device", "cpu", "--distributed"]


def _run(command: list[str], timeout: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout)


def _metrics(run: Path) -> list[dict]:
    with open(run / "metrics.csv") as f:
        return list(csv.DictReader(f))


def test_rank_shards_are_equal_contiguous_and_cover_a_divisible_batch():
    rows = torch.arange(10).numpy()
    shards = [Ranks(r, 3, r).shard(rows).tolist() for r in range(3)]
    assert shards == [[0, 1, 2], [3, 4, 5], [6, 7, 8]]  # the remainder (9) is dropped
    parts = [Ranks(r, 3, r).split(rows).tolist() for r in range(3)]
    assert sum(parts, []) == rows.tolist()


def test_one_ddp_step_on_two_processes_equals_one_step_on_the_whole_batch(tmp_path):
    single = _run([sys.executable, str(HELPER), str(tmp_path / "single.pt")])
    assert single.returncode == 0, single.stderr
    ddp = _run([*TORCHRUN, str(HELPER), str(tmp_path / "ddp.pt")])
    assert ddp.returncode == 0, ddp.stderr
    a = torch.load(tmp_path / "single.pt", weights_only=True)
    b = torch.load(tmp_path / "ddp.pt", weights_only=True)
    assert sorted(a) == sorted(b) == ["ganet-tiny", "inbilstm-tiny", "rssm-det-tiny"]
    for model in a:
        for part in ("grads", "weights"):
            assert a[model][part].keys() == b[model][part].keys() and a[model][part]
            for key, value in a[model][part].items():
                scale = max(1.0, value.abs().max().item())
                torch.testing.assert_close(b[model][part][key], value, rtol=1e-5, atol=1e-6 * scale)
        moved = [k for k in a[model]["grads"] if a[model]["grads"][k].abs().max() > 0]
        assert len(moved) > len(a[model]["grads"]) // 2  # the step moved most weights


def test_torchrun_training_writes_a_run_that_resumes_and_refuses_another_world_size(tiny_dataset_dir, tmp_path, capsys):
    run = tmp_path / "ddp"
    first = _run([*TORCHRUN, *TRAIN, "--data", str(tiny_dataset_dir), "--out", str(run), "--epochs", "2"])
    assert first.returncode == 0, first.stderr
    assert first.stdout.count("best validation loss") == 1  # printed by rank 0 only
    rows = _metrics(run)
    assert [r["epoch"] for r in rows] == ["1", "2"]
    assert all(float(r["train_loss"]) > 0 and float(r["val_loss"]) > 0 for r in rows)
    checkpoint = load_checkpoint(run / "best.pt")
    assert checkpoint.name == "rssm-res-tiny"
    payload = torch.load(run / "last.pt", weights_only=True)
    assert payload["training"]["world_size"] == 2 and payload["training"]["epoch"] == 2
    resumed = _run([*TORCHRUN, *TRAIN, "--data", str(tiny_dataset_dir), "--out", str(run), "--epochs", "3"])
    assert resumed.returncode == 0, resumed.stderr
    assert [r["epoch"] for r in _metrics(run)] == ["1", "2", "3"]
    assert [r["train_loss"] for r in _metrics(run)[:2]] == [r["train_loss"] for r in rows]
    # one process cannot resume a 2-process run
    single = [a for a in TRAIN[2:] if a != "--distributed"]
    code = main([*single, "--data", str(tiny_dataset_dir), "--out", str(run), "--epochs", "4"])
    assert code != 0 and "trained on 2 process(es)" in capsys.readouterr().err


def test_distributed_outside_torchrun_and_torchrun_without_distributed_fail_in_one_line(tiny_dataset_dir, tmp_path):
    args = ["--data", str(tiny_dataset_dir), "--out", str(tmp_path / "run"), "--epochs", "1"]
    alone = _run([sys.executable, *TRAIN, *args])
    assert alone.returncode != 0 and "runs under torchrun" in alone.stderr and "Traceback" not in alone.stderr
    undeclared = _run([*TORCHRUN, *[a for a in TRAIN if a != "--distributed"], *args])
    assert undeclared.returncode != 0 and "add --distributed" in undeclared.stderr
    assert not (tmp_path / "run" / "last.pt").exists()
