"""The node set's ROS interface, defined once: topic names, message types and QoS, the services.

Names are relative (``rope/state``), so a node started in a namespace (``-r __ns:=/r1``) uses
``/r1/rope/state``; in the default namespace they are the ``/rope/...`` topics of docs/ros.md.
This module has no ROS import: the nodes turn a :class:`Topic` into an rclpy QoS profile
(``ropedreamer_ros.topics``), the bag writer into rosbag2's metadata record.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Topic:
    """One topic: relative ``name``, ROS 2 ``type_name``, KEEP_LAST ``depth``, reliable,
    ``latched`` (transient local: a late subscriber gets the last ``depth`` samples) and
    ``recorded`` (the recorder stores it)."""

    name: str
    type_name: str
    depth: int
    latched: bool = False
    recorded: bool = True

    def resolved(self, namespace: str = "/") -> str:
        """The absolute name in ``namespace``: ``/rope/state``, ``/r1/rope/state``."""
        return f"{namespace.rstrip('/')}/{self.name}"


STATE = Topic("rope/state", "geometry_msgs/msg/PoseArray", depth=100)
"""The rope (one pose per point), after every executed action and at ``state_rate_hz``. Depth
100: a short rope executes an action every few milliseconds, and a reliable KEEP_LAST writer
overwrites samples a slow reader has not taken; 100 covers a 50-action plan with the
republished states in between."""
LATEST_STATE = Topic("rope/state/latest", "geometry_msgs/msg/PoseArray", depth=1, latched=True, recorded=False)
"""The same messages as ``rope/state`` whenever the rope changes, latched: a late subscriber gets
the rope as it is at once (not recorded: it repeats ``rope/state``)."""
EXECUTED_ACTION = Topic("rope/executed_action", "std_msgs/msg/Float64MultiArray", depth=100)
"""``[segment, dx, dy]`` of every executed action, just before the state it produced (its layout
label names both states' stamps, see :func:`messages.codec.encode_executed_action`)."""
ACTION = Topic("rope/action", "std_msgs/msg/Float64MultiArray", depth=100)
"""Action plans: rows ``[segment, dx_m, dy_m]``. Depth 100: a burst of plans waits in full for
the nodes, which then count every plan they supersede (none is overwritten unseen)."""
FORECAST = Topic("rope/forecast", "trajectory_msgs/msg/MultiDOFJointTrajectory", depth=10)
"""One forecast per plan: a point per planned step, a transform per rope point."""
FORECAST_PLAN = Topic("rope/forecast/plan", "std_msgs/msg/Float64MultiArray", depth=10)
"""The plan each forecast answers, just before it: its rows as forecast (up to ``horizon``),
labelled ``plan <id> from <sec>.<nanosec>`` (:func:`messages.codec.encode_plan_record`)."""
FORECAST_SPREAD = Topic("rope/forecast/spread", "std_msgs/msg/Float64MultiArray", depth=10)
"""Only with the predictor's ``spread_samples`` > 0: after each forecast, per step and point the
radius [m] around it that holds 90% of the sampled ropes, layout ``[H, L]``, labelled ``spread of
plan <id> from <sec>.<nanosec>`` (:func:`messages.codec.encode_spread`)."""
FORECAST_MARKERS = Topic("rope/forecast/markers", "visualization_msgs/msg/MarkerArray", depth=10)
"""RViz line strips of each forecast (built only while someone subscribes)."""
FORECAST_SPREAD_MARKERS = Topic("rope/forecast/spread/markers", "visualization_msgs/msg/MarkerArray", depth=10)
"""RViz bands of each forecast's spread at every 10th step and the last (only with
``spread_samples`` > 0, built only while someone subscribes;
:func:`messages.codec.encode_spread_markers`)."""
HELD_SEGMENT = Topic("rope/held_segment", "std_msgs/msg/Int32", depth=1, latched=True)
"""The segment the gripper holds, latched: published at start and whenever it changes."""
GOAL = Topic("rope/goal", "geometry_msgs/msg/PoseArray", depth=1, latched=True)
"""The rope shape the planner moves the rope to (one pose per point, as ``rope/state``), latched:
a planner started later still gets it."""
PLAN_STATUS = Topic("rope/plan/status", "std_msgs/msg/String", depth=10)
"""The planner's progress, one line per decision or event (``planning``, ``reached``, ...)."""
PLAN_MARKERS = Topic("rope/plan/markers", "visualization_msgs/msg/MarkerArray", depth=10)
"""RViz line strips of the goal and of the rope the current plan is expected to reach."""

TOPICS: tuple[Topic, ...] = (
    STATE,
    LATEST_STATE,
    ACTION,
    EXECUTED_ACTION,
    FORECAST,
    FORECAST_PLAN,
    FORECAST_SPREAD,
    FORECAST_MARKERS,
    FORECAST_SPREAD_MARKERS,
    HELD_SEGMENT,
    GOAL,
    PLAN_STATUS,
    PLAN_MARKERS,
)
"""Everything the node set publishes."""
RECORDED: tuple[Topic, ...] = tuple(topic for topic in TOPICS if topic.recorded)
"""What the recorder records."""

RESET_SERVICE = "rope/reset"
"""std_srvs/srv/Trigger on the sim: a straight rope, the held segment grasped again; the
predictor's history sees it as a reset (the executed action is marked ``reset``)."""


def topic_types(namespace: str = "/") -> dict[str, str]:
    """Absolute topic name in ``namespace`` -> type name, for every topic the recorder records."""
    return {topic.resolved(namespace): topic.type_name for topic in RECORDED}
