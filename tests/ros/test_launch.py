"""The launch file: its structure everywhere, its real launch description where ``launch`` imports."""

from __future__ import annotations

import ast
import importlib.util
import os
from pathlib import Path

import pytest

LAUNCH = Path(__file__).resolve().parents[2] / "ropedreamer_ros" / "launch" / "ropedreamer.launch.py"


def test_launch_file_starts_the_three_nodes_with_the_params_file():
    tree = ast.parse(LAUNCH.read_text())
    nodes = [c for c in ast.walk(tree) if isinstance(c, ast.Call) and getattr(c.func, "id", "") == "Node"]
    executables = {kw.value.value for c in nodes for kw in c.keywords if kw.arg == "executable"}
    assert {"sim", "predictor", "recorder"} <= executables
    assert "ropedreamer.yaml" in LAUNCH.read_text()
    assert any(isinstance(f, ast.FunctionDef) and f.name == "generate_launch_description" for f in tree.body)


def test_launch_description_builds(ros_install, monkeypatch):
    if importlib.util.find_spec("launch") is None or importlib.util.find_spec("launch_ros") is None:
        pytest.skip("launch / launch_ros are not on PyPI; this runs on a ROS 2 Jazzy install")
    prefix = str(ros_install / "ropedreamer_ros")
    monkeypatch.setenv("AMENT_PREFIX_PATH", ":".join(filter(None, [prefix, os.environ.get("AMENT_PREFIX_PATH")])))
    spec = importlib.util.spec_from_file_location("ropedreamer_launch", LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    assert len(description.entities) >= 6
