"""Each node declares the parameters of its settings class (ropedreamer_core.node_settings), the ones
the shipped parameter file lists for it."""

from __future__ import annotations

import importlib

import pytest

from ropedreamer_core.node_settings import NODE_SETTINGS
from ropedreamer_core.settings import ros_params

MODULES = {
    "rope_sim": "sim_node",
    "rope_predictor": "predictor_node",
    "rope_recorder": "recorder_node",
    "rope_planner": "planner_node",
}


@pytest.mark.parametrize("node", sorted(NODE_SETTINGS))
def test_each_node_declares_the_parameters_of_its_settings(ros_install, node):
    module = importlib.import_module(f"ropedreamer_ros.{MODULES[node]}")  # from the install tree (ros_install)
    assert module.__file__.startswith(str(ros_install))
    declared = {param.name: param for param in module.PARAMS}
    assert declared == {param.name: param for param in ros_params(NODE_SETTINGS[node])}
