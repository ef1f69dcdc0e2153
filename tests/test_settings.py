"""Settings defined once: flags, node parameters, the parameter file and dataclasses built from dicts."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from ropedreamer_core.commands.common import Parser
from ropedreamer_core.data.shards import GenerationSpec
from ropedreamer_core.node_settings import (
    NODE_SETTINGS,
    PlannerNodeSettings,
    SimSettings,
    ros_config_yaml,
    with_parameter_docs,
)
from ropedreamer_core.planning.cem import PlannerConfig
from ropedreamer_core.settings import (
    REQUIRED,
    Param,
    add_arguments,
    build,
    check_settings,
    given,
    markdown_table,
    ros_params,
    setting,
    yaml_section,
)
from ropedreamer_core.sim.scene import RopeSceneConfig
from ropedreamer_core.training.trainer import TrainConfig

CONFIG = Path(__file__).resolve().parents[1] / "ropedreamer_ros" / "config" / "ropedreamer.yaml"
ROS_DOCS = Path(__file__).resolve().parents[1] / "docs" / "ros.md"


@dataclasses.dataclass(frozen=True)
class Inner:
    rate_hz: float = setting(2.0, "how often [Hz]", low=0.01, high=100.0, runtime=True)
    mode: str = setting("fast", "which path", choices=("fast", "eager"))


@dataclasses.dataclass(frozen=True)
class Outer:
    count: int = setting(REQUIRED, "how many", low=1, flag="n")
    verbose: bool = setting(False, "say more")
    label: str = setting("it's 50%", "a label")
    tiny: float = setting(1e-5, "a small number [m]", low=0.0)
    inner: Inner = dataclasses.field(default_factory=Inner)
    internal: int = 7  # no setting: offered nowhere


def parse(cls, argv, **options):
    parser = Parser(prog="t")
    add_arguments(parser, cls, **options)
    return parser.parse_args(argv)


def test_flags_take_their_names_types_defaults_and_ranges_from_the_fields(capsys):
    args = parse(Outer, ["--n", "3", "--rate-hz", "5", "--verbose"])
    assert given(args, Outer) == {
        "count": 3,
        "verbose": True,
        "label": "it's 50%",
        "tiny": 1e-5,
        "rate_hz": 5.0,
        "mode": "fast",
    }
    assert build(Outer, given(args, Outer)) == Outer(3, True, inner=Inner(rate_hz=5.0))
    for argv, reason in [
        (["--n", "0"], "argument --n: must be at least 1, got 0"),
        (["--n", "2", "--rate-hz", "500"], "argument --rate-hz: must be at most 100, got 500.0"),
        (["--n", "2", "--mode", "turbo"], "argument --mode: must be one of fast, eager, got 'turbo'"),
        (["--n", "two"], "argument --n: expected an integer, got 'two'"),
        (["--n", "2", "--tiny", "nan"], "argument --tiny: expected a number, got 'nan'"),
        ([], "the following arguments are required: --n"),
    ]:
        with pytest.raises(SystemExit) as stopped:
            parse(Outer, argv)
        assert stopped.value.code == 2 and reason in capsys.readouterr().err
    parser = Parser(prog="t")
    add_arguments(parser, Outer)
    text = parser.format_help()
    assert "how often [Hz] (default 2)" in text and "a label (default it's 50%)" in text
    assert "--verbose, --no-verbose" in text and "say more (default off)" in text and "--internal" not in text


def test_unset_flags_leave_their_settings_to_what_is_set_first_and_only_picks_some():
    args = parse(Outer, ["--n", "4"], unset=True, only=("count", "rate_hz"))
    assert given(args, Outer) == {"count": 4}
    assert build(Outer, {"rate_hz": 9.0, **given(args, Outer)}) == Outer(4, inner=Inner(rate_hz=9.0))
    args = parse(Outer, [], defaults={"count": 16}, only=("count",))
    assert given(args, Outer) == {"count": 16}
    with pytest.raises(TypeError, match="no setting frobnicate"):
        parse(Outer, [], only=("frobnicate",))


def test_build_refuses_unknown_names_and_fills_nested_settings_by_their_own_names():
    spec = build(GenerationSpec, {"n_trajectories": 5, "n_segments": 12, "joints": "universal"})
    assert spec == GenerationSpec(5, scene=RopeSceneConfig(n_segments=12, joints="universal"))
    with pytest.raises(ValueError, match="unknown GenerationSpec setting n_segmnets; known: "):
        build(GenerationSpec, {"n_trajectories": 5, "n_segmnets": 12})
    node = build(PlannerNodeSettings, {"samples": 64, "seed": 3, "threads": 1})
    assert node.cem == PlannerConfig(samples=64, seed=3) and node.threads == 1


def test_the_settings_ranges_are_the_dataclasses_checks():
    with pytest.raises(ValueError, match="epochs must be at least 1, got 0"):
        TrainConfig(epochs=0)
    with pytest.raises(ValueError, match="precision must be one of fp32, bf16, got 'fp16'"):
        TrainConfig(precision="fp16")
    with pytest.raises(ValueError, match="lr must be positive"):  # inside the range [0, ...), not positive
        TrainConfig(lr=0.0)
    check_settings(TrainConfig(loss_space=None))  # None: the model's own


def test_node_parameters_flatten_nested_settings_and_leave_internals_out():
    params = {p.name: p for p in ros_params(PlannerNodeSettings)}
    assert params["samples"] == Param("samples", 256, "CEM samples per round", low=2, high=65_536)
    assert params["time_budget_s"].default == PlannerConfig().time_budget_s
    assert "elite_fraction" not in params and "cem" not in params
    assert ros_params(SimSettings)[0] == Param("segments", RopeSceneConfig().n_segments, "rope segments L", 3, 1000)
    sim = {p.name: p for p in ros_params(SimSettings)}
    assert sim["state_rate_hz"].check(2) == 2.0  # an integer for a float
    with pytest.raises(ValueError, match="state_rate_hz must be at least 0.01, got 0.0"):
        sim["state_rate_hz"].check(0.0)
    with pytest.raises(ValueError, match="segments must be int, got 2.5"):
        sim["segments"].check(2.5)
    with pytest.raises(TypeError, match="count of Outer has no default"):
        ros_params(Outer)


def test_a_yaml_section_reads_back_as_the_defaults():
    @dataclasses.dataclass(frozen=True)
    class Node:
        tiny: float = setting(1e-5, "small [m]")
        name: str = setting("", "empty")
        word: str = setting("yes", "a YAML word")
        flag: bool = setting(True, "on", runtime=True)

    text = yaml_section("n", Node)
    assert yaml.safe_load(text) == {"n": {"ros__parameters": {"tiny": 1e-5, "name": "", "word": "yes", "flag": True}}}
    assert "    flag: true     # on (runtime)\n" in text  # comments aligned


def test_the_shipped_parameter_file_is_the_one_the_settings_write():
    """Regenerate it with tools/write_ros_config.py after changing a setting."""
    assert CONFIG.read_text() == ros_config_yaml()
    loaded = yaml.safe_load(CONFIG.read_text())
    assert list(loaded) == list(NODE_SETTINGS)
    for node, settings in NODE_SETTINGS.items():
        assert loaded[node]["ros__parameters"] == {p.name: p.default for p in ros_params(settings)}


def test_the_ros_docs_hold_the_parameter_tables_the_settings_write():
    """Regenerate them with tools/write_ros_config.py after changing a setting."""
    text = ROS_DOCS.read_text()
    assert with_parameter_docs(text) == text
    for settings in NODE_SETTINGS.values():
        assert markdown_table(settings) in text


def test_a_parameter_table_shows_defaults_ranges_choices_and_runtime():
    @dataclasses.dataclass(frozen=True)
    class Node:
        rate: float = setting(2.0, "rate [Hz]", low=0.01, high=1000.0, runtime=True)
        depth: int = setting(4, "depth", low=1)
        mode: str = setting("fast", "path", choices=("fast", "eager"))
        on: bool = setting(False, "a|b")

    assert markdown_table(Node).splitlines()[2:] == [
        "| `rate` | `2` | 0.01 to 1000 | yes | rate [Hz] |",
        "| `depth` | `4` | ≥ 1 |  | depth |",
        '| `mode` | `"fast"` | `fast` or `eager` |  | path |',
        "| `on` | false |  |  | a/b |",
    ]
    with pytest.raises(ValueError, match="no parameter block"):
        with_parameter_docs("# a page without the markers")


def test_parser_flags_of_train_come_from_train_config():
    from ropedreamer_core.cli import build_parser

    args = build_parser().parse_args(["train", "--data", "d", "--out", "o", "--max-batches", "5", "--no-mirror"])
    assert given(args, TrainConfig) == {"max_batches_per_epoch": 5, "mirror": False}  # the rest: the preset's
