"""The README's quick starts work as written: the Python block and the researcher's commands
(the ROS block: tests/ros/test_readme_ros.py)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_python_quick_start_forecasts_a_simulated_rope_to_within_centimetres(quick_start, tmp_path):
    script = tmp_path / "quick_start.py"
    script.write_text(quick_start("Python"))
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert result.returncode == 0, result.stderr
    line = re.search(r"forecast RMSE per step \[mm\]: \[([^\]]*)\]", result.stdout)
    assert line, result.stdout
    rmse_mm = [float(x) for x in line.group(1).split()]
    assert len(rmse_mm) == 10
    # the shipped model on 10 steps of its own scene: millimetres at first, centimetres at most
    assert rmse_mm[0] < 15 and max(rmse_mm) < 60, rmse_mm


@pytest.mark.slow
def test_the_research_quick_start_generates_trains_evaluates_and_plans(quick_start, tmp_path):
    """Run in an empty directory with this venv as ``.venv``, as in a fresh checkout."""
    (tmp_path / ".venv").symlink_to(Path(sys.prefix))
    env = {k: v for k, v in os.environ.items() if k != "VIRTUAL_ENV"}
    script = ["bash", "-e", "-c", quick_start("research")]
    result = subprocess.run(script, capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert (tmp_path / "runs" / "quick" / "best.pt").is_file()
    report = json.loads((tmp_path / "runs" / "quick_eval" / "report.json").read_text())
    model = report["models"]["rssm-res-tiny (quick)"]
    assert report["rollouts"] >= 1 and len(model["rmse_mm_mean"]) == report["horizon"] == 50
    assert max(model["link_error_mm_mean"]) < 0.01  # a kinematic chain, even untrained
    rows = json.loads((tmp_path / "runs" / "quick_plan" / "plan_eval.json").read_text())["rows"]["3"]
    assert rows["oracle (the goal's actions)"]["final_rmse_mm_mean"] < 1e-6  # the sim replays exactly
    assert rows["MPC, rssm-res-tiny"]["episodes"] == 2


DOCS = [REPO / "README.md", REPO / "models" / "MODEL_CARD.md", *sorted((REPO / "docs").glob("*.md"))]


def test_the_readme_is_a_door_not_a_log():
    lines = (REPO / "README.md").read_text().splitlines()
    assert len(lines) <= 200
    starts = [i for i, line in enumerate(lines) if line.startswith("## Quick start: ")]
    assert len(starts) == 3 and max(starts) < 120


def test_every_relative_link_and_image_in_the_docs_resolves():
    for page in DOCS:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            assert (page.parent / target).exists(), f"{page.relative_to(REPO)} links to {target}, which is missing"


def test_the_docs_hold_no_session_bound_wording():
    for page in DOCS:
        text = page.read_text().lower()
        for phrase in ("busy hour", "quiet day", "quieter day", "git show", "shipped then", "this session"):
            assert phrase not in text, f"{page.relative_to(REPO)} says '{phrase}'"


def test_the_ros_docs_list_every_topic_with_its_type():
    from ropedreamer_core.interfaces import TOPICS

    text = (REPO / "docs" / "ros.md").read_text()
    for topic in TOPICS:
        row = re.search(rf"^\| `/{re.escape(topic.name)}` \| ([^|]+) \| ([^|]+) \|", text, re.M)
        assert row, f"docs/ros.md has no row for /{topic.name}"
        assert row.group(1).strip() == topic.type_name.replace("/msg/", "/"), topic.name
        assert row.group(2).startswith(f"depth {topic.depth}") and ("latched" in row.group(2)) == topic.latched
