"""The settings of the ROS nodes (``ropedreamer_ros``): each node declares the parameters of its
class here (:func:`ropedreamer_core.settings.ros_params`); ``config/ropedreamer.yaml`` is
:func:`ros_config_yaml` and the parameter tables of ``docs/ros.md`` are :func:`ros_parameter_docs`
(both written by ``tools/write_ros_config.py``).

Defaults that are another component's are taken from it: the sim's rope from
:class:`~ropedreamer_core.sim.scene.RopeSceneConfig`, the planner's CEM settings from
:class:`~ropedreamer_core.planning.cem.PlannerConfig`, the forecast length and warm-up from the
evaluation protocol (:mod:`ropedreamer_core.evaluation.open_loop`).
"""

from __future__ import annotations

import dataclasses

from ropedreamer_core.evaluation.open_loop import HORIZON, WARMUP
from ropedreamer_core.perception import DEFAULT_LENGTH_TOLERANCE, ROPE_INPUTS, SETTLE_FRAMES
from ropedreamer_core.planning.cem import PlannerConfig
from ropedreamer_core.settings import markdown_table, setting, yaml_section
from ropedreamer_core.sim.scene import MIN_SEGMENTS, RopeSceneConfig

_CHECKPOINT = "a best.pt from `ropedreamer train`; empty: the shipped checkpoint"


@dataclasses.dataclass(frozen=True)
class PlanLimits:
    """What the sim and the predictor accept in a plan on ``rope/action``."""

    max_step_m: float = setting(0.1, "longest accepted action displacement [m]", low=0.0, high=10.0, runtime=True)
    max_plan_actions: int = setting(1000, "longest accepted plan [actions]", low=1, high=1_000_000, runtime=True)


@dataclasses.dataclass(frozen=True)
class RopeInputSettings:
    """How the predictor and the planner take the ropes they receive
    (:class:`~ropedreamer_core.perception.RopeInput`)."""

    rope_input: str = setting(
        "auto",
        "how ropes are taken: auto (L points one link length +-1% apart as they are, any other rope through the "
        "perception front end: resampled by arc length, settled over perception_frames, renumbered), exact "
        "(L points within link_tolerance, else refused) or perception (every rope through the front end)",
        choices=ROPE_INPUTS,
    )
    length_tolerance: float = setting(
        DEFAULT_LENGTH_TOLERANCE,
        "relative rope-length difference accepted from a perception system's rope",
        low=0.0,
        high=1.0,
    )
    perception_frames: int = setting(
        SETTLE_FRAMES, "frames of one settled rope that make a perceived rope a state", low=1, high=100
    )


@dataclasses.dataclass(frozen=True)
class SimSettings:
    """``rope_sim`` (:mod:`ropedreamer_ros.sim_node`)."""

    segments: int = setting(RopeSceneConfig.n_segments, "rope segments L", low=MIN_SEGMENTS, high=1000)
    link_length_m: float = setting(RopeSceneConfig.link_length_m, "segment length [m]", low=1e-4, high=1.0)
    seed: int = setting(0, "picks the held segment when grasp_segment is -1")
    grasp_segment: int = setting(-1, "segment held at start; -1: random from seed", low=-1)
    regrasp: bool = setting(False, "a plan on another segment re-grasps (else it is refused)", runtime=True)
    state_rate_hz: float = setting(2.0, "rope/state republished at this rate [Hz]", low=0.01, high=1000.0, runtime=True)
    limits: PlanLimits = dataclasses.field(default_factory=PlanLimits)
    plan_policy: str = setting(
        "preempt", "preempt: the newest plan wins; queue: plans run in arrival order", choices=("preempt", "queue")
    )
    queue_depth: int = setting(4, "plans waiting while one executes (plan_policy queue)", low=1, high=1000)
    frame_id: str = setting("world", "frame of rope/state")


@dataclasses.dataclass(frozen=True)
class PredictorSettings:
    """``rope_predictor`` (:mod:`ropedreamer_ros.predictor_node`)."""

    checkpoint: str = setting("", _CHECKPOINT)
    horizon: int = setting(HORIZON, "forecast steps per plan (a longer plan is cut)", low=1, high=10_000, runtime=True)
    warmup: int = setting(WARMUP, "observed steps filtered into the latent state", low=1, high=1000)
    limits: PlanLimits = dataclasses.field(default_factory=PlanLimits)
    ropes: RopeInputSettings = dataclasses.field(default_factory=RopeInputSettings)
    link_tolerance: float = setting(
        0.1, "relative link-length error accepted in rope/state (rope_input exact)", low=0.0, high=1.0, runtime=True
    )
    stale_after_s: float = setting(
        5.0, "warn when the newest state is older than this at a plan [s]", low=0.0, runtime=True
    )
    inference: str = setting(
        "fast",
        "forecast path: fast (native kernel, fp16 weights, within 0.5 mm) or eager (fp32 PyTorch reference)",
        choices=("fast", "eager"),
    )
    threads: int = setting(
        2, "inference threads (the fast kernel runs RopeDreamer-Res's two chains on 2)", low=1, high=256
    )
    frame_id: str = setting("world", "frame of the forecast markers")
    spread_samples: int = setting(
        0,
        "after each forecast, draw this many from the model's prior and publish each step's per-point 90% radius "
        "on rope/forecast/spread (calibrated when the checkpoint carries a calibration; 0: off)",
        low=0,
        high=4096,
    )


@dataclasses.dataclass(frozen=True)
class RecorderSettings:
    """``rope_recorder`` (:mod:`ropedreamer_ros.recorder_node`)."""

    output_dir: str = setting("", "bag directory to create; empty: rope_<date>_<time>")
    flush_period_s: float = setting(1.0, "the bag is made durable this often [s] (what a kill -9 can lose)", low=0.01)


@dataclasses.dataclass(frozen=True)
class PlannerNodeSettings:
    """``rope_planner`` (:mod:`ropedreamer_ros.planner_node`): the CEM planner's settings
    (``samples``, ``horizon``, ``iterations``, ``time_budget_s``, ``seed``) and the node's own."""

    checkpoint: str = setting("", _CHECKPOINT)
    cem: PlannerConfig = dataclasses.field(default_factory=PlannerConfig)
    goal_tolerance_m: float = setting(0.02, "RMSE to the goal that counts as reached [m]", low=0.0, runtime=True)
    max_actions: int = setting(100, "actions per goal before giving up", low=1, high=1_000_000, runtime=True)
    publish: str = setting("first", "what to publish per decision", choices=("first", "whole"), runtime=True)
    plan_timeout_s: float = setting(
        5.0, "replan when no row of the plan executed for this long [s]", low=0.1, runtime=True
    )
    warmup: int = setting(WARMUP, "observed steps filtered into the model's state", low=1, high=1000)
    ropes: RopeInputSettings = dataclasses.field(default_factory=RopeInputSettings)
    link_tolerance: float = setting(
        0.1, "relative link-length error accepted in states and goals (rope_input exact)", low=0.0, high=1.0
    )
    threads: int = setting(2, "inference threads", low=1, high=256)
    frame_id: str = setting("world", "frame of the plan markers")


NODE_SETTINGS: dict[str, type] = {
    "rope_sim": SimSettings,
    "rope_predictor": PredictorSettings,
    "rope_recorder": RecorderSettings,
    "rope_planner": PlannerNodeSettings,
}
"""Each node's name and settings, in the order of the parameter file."""

_HEADER = """\
# Parameters of the RopeDreamer node set (ros2 launch ropedreamer_ros ropedreamer.launch.py) at their
# defaults, written by tools/write_ros_config.py from ropedreamer_core/node_settings.py (edit them there).
# `ros2 param describe /rope_sim <name>` shows each one's description and range; a bad value
# stops the node with one line, a misspelt name is logged with the closest known one.
"""


def ros_config_yaml() -> str:
    """The text of ``ropedreamer_ros/config/ropedreamer.yaml``: every node's parameters at their defaults."""
    return _HEADER + "".join(yaml_section(node, settings) for node, settings in NODE_SETTINGS.items())


RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
"""The parameters every rclpy node declares itself, beside its own."""

_DOCS_BEGIN = (
    "<!-- parameters:begin (generated by tools/write_ros_config.py"
    " from ropedreamer_core/node_settings.py; do not edit) -->"
)
_DOCS_END = "<!-- parameters:end -->"


def ros_parameter_docs() -> str:
    """The generated part of ``docs/ros.md``: one table per node of every parameter it declares."""
    sections = [f"\n#### `{node}`\n\n{markdown_table(settings)}" for node, settings in NODE_SETTINGS.items()]
    rclpy_own = ", ".join(f"`{name}`" for name in RCLPY_PARAMETERS)
    return (
        f"{_DOCS_BEGIN}\n"
        + "".join(sections)
        + f"\nEvery node also has rclpy's own parameters {rclpy_own}; `use_sim_time:=true` is refused"
        " (the nodes stamp with the wall clock and nothing publishes `/clock`).\n" + f"{_DOCS_END}"
    )


def with_parameter_docs(text: str) -> str:
    """``text`` (``docs/ros.md``) with the block between its parameter markers replaced by
    :func:`ros_parameter_docs`; ``ValueError`` when the markers are missing."""
    begin, end = text.find(_DOCS_BEGIN), text.find(_DOCS_END)
    if begin < 0 or end < begin:
        raise ValueError(f"no parameter block ({_DOCS_BEGIN} ... {_DOCS_END}) found")
    return text[:begin] + ros_parameter_docs() + text[end + len(_DOCS_END) :]
