"""``ropedreamer generate --backend ray``: bit-identical to the local backend, a killed Ray worker's
shard re-run, a killed run resumed. Each test starts its own local Ray cluster of 2 CPUs (through
the CLI, as a user would) and ends every process of it by process group."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ropedreamer_core.data.dataset import load_dataset
from ropedreamer_core.data.generate import GenerationSpec, generate_dataset
from ropedreamer_core.data.ray_backend import TASK_NAME
from ropedreamer_core.sim import RopeSceneConfig

pytestmark = pytest.mark.slow  # simulation, training or several processes per test (make test-fast leaves them out)

pytest.importorskip("ray")

CLI = [sys.executable, "-m", "ropedreamer_core"]
# 6 shards of one trajectory, ~1 s of simulation each on this machine: long enough to kill a task
SPEC = GenerationSpec(n_trajectories=6, n_actions=30, seed=5, shard_size=1, scene=RopeSceneConfig(n_segments=20))
ARGS = ["--trajectories", "6", "--actions", "30", "--segments", "20", "--shard-size", "1", "--seed", "5"]


@pytest.fixture(scope="module")
def local_reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local")
    generate_dataset(SPEC, out, workers=1)
    return out


def _start(out: Path) -> subprocess.Popen:
    env = {**os.environ, "RAY_AUTH_MODE": "disabled", "RAY_USAGE_STATS_ENABLED": "0"}
    command = [*CLI, "generate", *ARGS, "--out", str(out), "--backend", "ray", "--workers", "2"]
    return subprocess.Popen(command, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _end_group(process: subprocess.Popen) -> None:
    """Kill every process of the run's session (driver, GCS, raylet, workers)."""
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    process.wait(timeout=30)


def _parent(pid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return 0


def _running_task_pids(driver: int) -> list[int]:
    """Ray worker processes below ``driver`` that are executing a shard task right now."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            title = (entry / "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
        except OSError:
            continue
        if title.startswith(f"ray::{TASK_NAME}"):
            pid, ancestor = int(entry.name), int(entry.name)
            for _ in range(6):
                ancestor = _parent(ancestor)
                if ancestor == driver:
                    found.append(pid)
                    break
    return found


def _run_to_the_end(out: Path) -> str:
    """Run the CLI on ``out`` to completion; asserts success and returns its output."""
    process = _start(out)
    try:
        output = process.communicate(timeout=240)[0].decode()
    finally:
        _end_group(process)
    assert process.returncode == 0, output
    return output


def _assert_same_files(a: Path, b: Path) -> None:
    names = sorted(p.name for p in a.glob("shard_*[0-9].npz"))
    assert names == sorted(p.name for p in b.glob("shard_*[0-9].npz")) and len(names) == SPEC.n_shards
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert load_dataset(a).manifest["split"] == load_dataset(b).manifest["split"]


def test_ray_backend_writes_the_local_backends_bytes(tmp_path, local_reference):
    output = _run_to_the_end(tmp_path)
    assert "wrote 6 trajectories" in output
    _assert_same_files(tmp_path, local_reference)


def test_a_killed_ray_worker_has_its_shard_rerun(tmp_path, local_reference):
    process = _start(tmp_path)
    killed = None
    try:
        deadline = time.monotonic() + 120
        while killed is None and time.monotonic() < deadline and process.poll() is None:
            pids = _running_task_pids(process.pid)
            if pids:
                killed = pids[0]
                os.kill(killed, signal.SIGKILL)
            time.sleep(0.02)
        output = process.communicate(timeout=240)[0].decode()
    finally:
        _end_group(process)
    assert killed is not None, "no Ray worker was seen running a shard task"
    assert process.returncode == 0, output
    _assert_same_files(tmp_path, local_reference)


def test_a_killed_run_resumes_with_the_missing_shards(tmp_path, local_reference):
    process = _start(tmp_path)
    try:
        deadline = time.monotonic() + 120
        while not list(tmp_path.glob("shard_*[0-9].npz")) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        _end_group(process)  # kill -9 of the driver and its cluster mid-run
    kept = {p.name: p.read_bytes() for p in tmp_path.glob("shard_*[0-9].npz")}
    assert 1 <= len(kept) < SPEC.n_shards
    with pytest.raises(ValueError, match="unfinished"):
        load_dataset(tmp_path)
    _run_to_the_end(tmp_path)
    assert {name: (tmp_path / name).read_bytes() for name in kept} == kept
    _assert_same_files(tmp_path, local_reference)
    assert np.isfinite(load_dataset(tmp_path).states).all()


def test_bench_generate_times_three_runs_of_identical_bytes(tmp_path, capsys):
    from ropedreamer_core.cli import main

    code = main(["bench-generate", "--out", str(tmp_path), "--trajectories", "2", "--actions", "3", "--segments", "10"])
    assert code == 0
    result = json.loads((tmp_path / "throughput.json").read_text())
    runs = [(r["backend"], r["workers"]) for r in result["runs"]]
    assert runs == [("local", 1), ("local", 2), ("ray", 2)]
    assert all(r["identical_to_local_1"] and r["trajectories_per_min"] > 0 for r in result["runs"])
    hours = result["estimate"]["hours_on_cores"]
    assert hours["1"] == pytest.approx(2 * hours["2"]) and hours["1"] > hours["64"] > 0
    per_worker_actions = result["runs"][1]["trajectories_per_min"] / 2 * 3
    assert hours["1"] == pytest.approx(10_000 * 100 / per_worker_actions / 60)
    assert "| ray | 2 |" in capsys.readouterr().out
