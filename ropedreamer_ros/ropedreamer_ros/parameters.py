"""Declared, described and checked node parameters.

Each node lists its parameters as :class:`Param` (type, default, description, range, whether it
may change at runtime), made from its settings class in ``ropedreamer_core.node_settings``.
:func:`declare` declares them with descriptors (``ros2 param describe`` shows the description
and range), checks the start-up values, and checks every runtime change in an on-set callback: a
value of the wrong type or out of range, or a change of a start-up-only parameter, is refused
with a reason. A change that every check accepted is handed to the node's ``apply`` callback
after it is set (a post-set callback), so it takes effect. An integer given for a
floating-point parameter (``-p state_rate_hz:=2``) is taken as that number. Overrides that name
no declared parameter (a misspelling) are logged with the closest name. ``use_sim_time`` is
refused: the nodes stamp with the wall clock and the sim does not publish ``/clock``.
"""

from __future__ import annotations

import difflib
from typing import Callable

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from ropedreamer_core.settings import Param
from ropedreamer_ros.runner import StartupError

__all__ = ["Param", "declare", "descriptor", "overrides_of"]

_TYPES = {
    bool: Parameter.Type.BOOL,
    int: Parameter.Type.INTEGER,
    float: Parameter.Type.DOUBLE,
    str: Parameter.Type.STRING,
}


def descriptor(param: Param) -> ParameterDescriptor:
    """Return the descriptor ``ros2 param describe`` shows for ``param``: its type, range and text."""
    kind = type(param.default)
    text = param.description + param.options + ("" if param.runtime else " (start-up only)")
    # dynamic typing for doubles, so that an integer override reaches Param.check
    described = ParameterDescriptor(name=param.name, description=text, dynamic_typing=kind is float)
    described.type = _TYPES[kind].value
    if kind is int and (param.low is not None or param.high is not None):
        low = int(param.low) if param.low is not None else -(2**63)
        high = int(param.high) if param.high is not None else 2**63 - 1
        described.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
    elif kind is float and (param.low is not None or param.high is not None):
        low = param.low if param.low is not None else -1e308
        high = param.high if param.high is not None else 1e308
        described.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    return described


def overrides_of(node: Node) -> dict[str, object]:
    """Return the values given for ``node``'s undeclared parameters (command line, parameter files, launch).

    They are read through a short-lived node of the same name and namespace in the same context,
    which declares every override it is given (``automatically_declare_parameters_from_overrides``):
    rclpy offers no public view of a node's overrides before they are declared. Parameters that
    ``node`` has declared already (rclpy's own, such as ``use_sim_time``) are left out. The probe
    has no parameter services and no rosout; it publishes its declarations on ``/parameter_events``.
    """
    declared = set(node.list_parameters([], 0).names)
    probe = rclpy.create_node(
        node.get_name(),
        namespace=node.get_namespace(),
        context=node.context,
        enable_rosout=False,
        start_parameter_services=False,
        automatically_declare_parameters_from_overrides=True,
    )
    try:
        names = [name for name in probe.list_parameters([], 0).names if name not in declared]
        return {parameter.name: parameter.value for parameter in probe.get_parameters(names)}
    finally:
        probe.destroy_node()


def declare(node: Node, params: list[Param], apply: Callable[[str, object], None] | None = None) -> dict[str, object]:
    """Declare ``params`` on ``node`` and return their checked start-up values.

    A bad start-up value raises ``StartupError`` (one line). Runtime changes are checked, then
    passed to ``apply(name, value)`` once they are set.
    """
    by_name = {p.name: p for p in params}
    given = overrides_of(node)
    values = {}
    for param in params:
        try:
            param.check(given.get(param.name, param.default))
        except ValueError as reason:
            raise StartupError(f"bad parameter: {reason}") from None
        try:
            declared = node.declare_parameter(param.name, param.default, descriptor(param)).value
        except Exception as error:  # rclpy's own refusals (its range check): one line, no traceback
            raise StartupError(f"parameter {param.name}: {error}") from None
        values[param.name] = param.check(declared)
    if node.get_parameter("use_sim_time").value:
        raise StartupError("use_sim_time is not supported: the node set stamps with the wall clock (no /clock)")
    for name in sorted(set(given) - set(by_name)):
        close = difflib.get_close_matches(name, list(by_name), n=1)
        hint = f" (did you mean {close[0]}?)" if close else ""
        node.get_logger().warning(f"unknown parameter {name!r} ignored{hint}; known: {', '.join(sorted(by_name))}")

    def validate(changes: list[Parameter]) -> SetParametersResult:
        for change in changes:
            param = by_name.get(change.name)
            if param is None:
                continue  # use_sim_time and rclpy's own: rclpy checks them
            if not param.runtime:
                return SetParametersResult(successful=False, reason=f"{param.name} is fixed at start-up")
            try:
                param.check(change.value)
            except ValueError as error:
                return SetParametersResult(successful=False, reason=str(error))
        if any(change.name == "use_sim_time" and change.value for change in changes):
            return SetParametersResult(successful=False, reason="use_sim_time is not supported")
        return SetParametersResult(successful=True)

    def applied(changes: list[Parameter]) -> None:
        for change in changes:
            param = by_name.get(change.name)
            if param is not None:
                apply(param.name, param.check(change.value))

    node.add_on_set_parameters_callback(validate)
    if apply is not None:
        node.add_post_set_parameters_callback(applied)
    return values
