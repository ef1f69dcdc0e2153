"""The `ropedreamer` command line: one-line errors, --help everywhere, a tiny real run."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ropedreamer_core.cli import build_parser

pytestmark = pytest.mark.slow  # simulation, training or several processes per test (make test-fast leaves them out)

ROOT = Path(__file__).resolve().parents[1]
SUBCOMMANDS = sorted(build_parser()._subparsers._group_actions[0].choices)


def run_cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ropedreamer_core", *args], capture_output=True, text=True, timeout=300, cwd=cwd
    )


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_subcommand_has_help(command):
    result = run_cli(command, "--help")
    assert result.returncode == 0
    assert f"usage: ropedreamer {command}" in result.stdout
    page = re.search(r"Details:\s+(\S+)\.\s*$", result.stdout)
    assert page and (ROOT / page.group(1)).is_file(), result.stdout[-200:]  # it names a page that exists
    assert "Writes " in result.stdout.replace("\n", " ")


@pytest.mark.parametrize(
    "args, code, fragment",
    [
        (["generate", "--trajectories", "0", "--out", "x"], 2, "--trajectories: must be at least 1, got 0"),
        (["generate", "--trajectories", "-3", "--out", "x"], 2, "--trajectories: must be at least 1, got -3"),
        (["generate", "--trajectories", "2", "--out", "x", "--segments", "2"], 2, "must be at least 3, got 2"),
        (["generate", "--trajectories", "2", "--out", "x", "--frobnicate"], 2, "unrecognized arguments"),
        (["generate", "--trajectories", "1", "--out", "/dev/null/data"], 1, "/dev/null/data"),
        (["generate", "--trajectories", "2", "--out", "x", "--joints", "hinge"], 2, "must be one of ball, universal"),
        (["generate", "--trajectories", "2", "--out", "x", "--workers", "0"], 2, "--workers: must be positive"),
        (["train", "--data", "x", "--out", "y", "--lr", "abc"], 2, "--lr: expected a number, got 'abc'"),
        (["plan-eval", "--out", "x", "--samples", "1"], 2, "--samples: must be at least 2, got 1"),
        (["dataset-info", "/nonexistent"], 1, "not a dataset"),
        (["no-such-command"], 2, "invalid choice"),
        (["benchmark", "--out", "x", "--models", "ganet-zz"], 2, "invalid choice"),
        (["benchmark", "--out", "x", "--minutes", "-1"], 1, "minutes >= 0"),
    ],
)
def test_bad_arguments_give_one_line_and_nonzero_exit(tmp_path, args, code, fragment):
    result = run_cli(*args, cwd=tmp_path)
    assert result.returncode == code
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert fragment in lines[0] and "Traceback" not in result.stderr


def test_generate_then_dataset_info(tmp_path):
    out = tmp_path / "data"
    result = run_cli("generate", "--trajectories", "2", "--actions", "3", "--segments", "6", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "wrote 2 trajectories x 3 actions" in result.stdout
    stats_file = tmp_path / "stats.json"
    result = run_cli("dataset-info", str(out), "--after-step", "0", "--json", str(stats_file))
    assert result.returncode == 0, result.stderr
    stats = json.loads(stats_file.read_text())
    assert stats["states"] == 2 * 3  # steps 1..3 of both trajectories
    assert sum(stats["count_histogram"].values()) == 6


def test_the_shipped_checkpoint_is_found_from_the_source_tree_the_environment_and_a_wheel_install(
    tmp_path, monkeypatch
):
    """One lookup: $ROPEDREAMER_MODELS first, then the source tree, then <prefix>/share/ropedreamer/models,
    which is where the wheel's data files put it (checked in the built wheel)."""
    import shutil
    import zipfile

    from ropedreamer_core import pretrained

    in_tree = pretrained.default_checkpoint()
    assert in_tree.parent.name == "models" and in_tree.name == pretrained.SHIPPED_CHECKPOINT
    elsewhere = tmp_path / "mine"
    elsewhere.mkdir()
    (elsewhere / pretrained.SHIPPED_CHECKPOINT).write_bytes(b"x")
    monkeypatch.setenv(pretrained.MODELS_ENV, str(elsewhere))
    assert pretrained.default_checkpoint() == elsewhere / pretrained.SHIPPED_CHECKPOINT
    # a regular install: no source tree beside the package, the file under the environment's prefix
    monkeypatch.delenv(pretrained.MODELS_ENV)
    monkeypatch.setattr(pretrained, "__file__", str(tmp_path / "site" / "ropedreamer_core" / "pretrained.py"))
    monkeypatch.setattr(sys, "prefix", str(tmp_path / "env"))
    with pytest.raises(FileNotFoundError, match="ROPEDREAMER_MODELS"):
        pretrained.default_checkpoint()
    share = tmp_path / "env" / "share" / "ropedreamer" / "models"
    share.mkdir(parents=True)
    (share / pretrained.SHIPPED_CHECKPOINT).write_bytes(b"x")
    assert pretrained.default_checkpoint() == share / pretrained.SHIPPED_CHECKPOINT
    # and the wheel does carry it to that place (built from a copy: the build leaves files behind)
    root, source = in_tree.parents[1], tmp_path / "source"
    source.mkdir()
    for part in ("pyproject.toml", "README.md", "ropedreamer_core", "models"):
        (shutil.copytree if (root / part).is_dir() else shutil.copy)(root / part, source / part)
    command = [
        sys.executable,
        "-m",
        "pip",
        "wheel",
        "--no-deps",
        "--no-build-isolation",
        "-q",
        "-w",
        str(tmp_path / "wheel"),
        str(source),
    ]
    subprocess.run(command, check=True, capture_output=True)
    names = zipfile.ZipFile(next((tmp_path / "wheel").glob("*.whl"))).namelist()
    assert any(n.endswith(f".data/data/share/ropedreamer/models/{pretrained.SHIPPED_CHECKPOINT}") for n in names)


def test_generate_with_universal_joints_records_them_for_the_physics_reference(tmp_path):
    from ropedreamer_core.evaluation.physics import scene_of

    out = tmp_path / "data"
    result = run_cli(
        "generate",
        "--trajectories",
        "2",
        "--actions",
        "2",
        "--segments",
        "6",
        "--joints",
        "universal",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["spec"]["scene"]["joints"] == "universal"
    scene, _ = scene_of(manifest)
    assert scene.joints == "universal" and scene.n_segments == 6
