"""``make plant-bugs`` stays in step with the code: every line it plants a bug in is still there,
once, and every test it names for a bug exists (the tool itself runs outside CI: minutes)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("plant_bugs", REPO / "tools" / "plant_bugs.py")
plant_bugs = importlib.util.module_from_spec(_spec)
sys.modules["plant_bugs"] = plant_bugs  # its dataclasses look their module up there
_spec.loader.exec_module(plant_bugs)


@pytest.mark.parametrize("bug", plant_bugs.BUGS, ids=lambda bug: bug.name)
def test_each_planted_line_occurs_once_and_its_tests_exist(bug):
    assert (REPO / bug.path).read_text().count(bug.line) == 1, f"{bug.path} no longer holds {bug.line!r} once"
    assert bug.planted != bug.line
    for test in bug.tests:
        path, _, name = test.partition("::")
        assert (REPO / path).is_file(), test
        assert not name or f"def {name}(" in (REPO / path).read_text(), f"{test} does not exist"
