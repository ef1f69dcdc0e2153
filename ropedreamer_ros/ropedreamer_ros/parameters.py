"""Declared, described and checked node parameters.

Each node lists its parameters as :class:`Param` (type, default, description, range, whether it
may change at runtime). :func:`declare` declares them with descriptors (``ros2 param describe``
shows the description and range), checks the start-up values, and installs a callback that
checks every runtime change: a value of the wrong type or out of range, or a change of a
start-up-only parameter, is refused with a reason; an accepted change is handed to the node's
``apply`` callback, so it takes effect. An integer given for a floating-point parameter
(``-p state_rate_hz:=2``) is taken as that number. Overrides that name no declared parameter
(a misspelling) are logged with the closest name. ``use_sim_time`` is refused: the nodes stamp
with the wall clock and the sim does not publish ``/clock``.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from ropedreamer_ros.runner import StartupError

_TYPES = {
    bool: Parameter.Type.BOOL,
    int: Parameter.Type.INTEGER,
    float: Parameter.Type.DOUBLE,
    str: Parameter.Type.STRING,
}


@dataclasses.dataclass(frozen=True)
class Param:
    """One parameter: ``default`` fixes its type; ``low``/``high`` bound numbers (inclusive)."""

    name: str
    default: bool | int | float | str
    description: str
    low: float | None = None
    high: float | None = None
    runtime: bool = False
    """May change while the node runs (else start-up only)."""
    choices: tuple[str, ...] = ()
    """The accepted values of a string parameter (empty: any string)."""

    def check(self, value: object) -> bool | int | float | str:
        """``value`` as this parameter's type; ``ValueError`` with the reason when it is not one."""
        kind = type(self.default)
        if kind is float and type(value) is int:
            value = float(value)
        if type(value) is not kind:
            raise ValueError(f"{self.name} must be {kind.__name__}, got {value!r}")
        if kind in (int, float):
            if self.low is not None and value < self.low:
                raise ValueError(f"{self.name} must be at least {self.low:g}, got {value}")
            if self.high is not None and value > self.high:
                raise ValueError(f"{self.name} must be at most {self.high:g}, got {value}")
        if self.choices and value not in self.choices:
            raise ValueError(f"{self.name} must be one of {', '.join(self.choices)}, got {value!r}")
        return value

    def descriptor(self) -> ParameterDescriptor:
        kind = type(self.default)
        options = f" ({' or '.join(self.choices)})" if self.choices else ""
        text = self.description + options + ("" if self.runtime else " (start-up only)")
        descriptor = ParameterDescriptor(name=self.name, description=text, dynamic_typing=kind is float)
        descriptor.type = _TYPES[kind].value
        if kind is int and (self.low is not None or self.high is not None):
            low = int(self.low) if self.low is not None else -(2**63)
            high = int(self.high) if self.high is not None else 2**63 - 1
            descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
        elif kind is float and (self.low is not None or self.high is not None):
            low = self.low if self.low is not None else -1e308
            high = self.high if self.high is not None else 1e308
            descriptor.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
        return descriptor


def declare(node: Node, params: list[Param], apply: Callable[[str, object], None] | None = None) -> dict[str, object]:
    """Declare ``params`` on ``node`` and return their checked start-up values.

    A bad start-up value raises ``StartupError`` (one line). Runtime changes are checked, then
    passed to ``apply(name, value)``.
    """
    by_name = {p.name: p for p in params}
    values = {}
    for param in params:
        try:
            # dynamic typing for doubles, so that an integer override reaches the check below
            raw = node.declare_parameter(param.name, param.default, param.descriptor()).value
        except Exception as error:  # rclpy's type / range exceptions: one line, no traceback
            override = node._parameter_overrides.get(param.name)
            try:
                param.check(override.value if override is not None else param.default)
            except ValueError as reason:
                raise StartupError(f"bad parameter: {reason}") from None
            raise StartupError(f"parameter {param.name}: {error}") from None
        try:
            values[param.name] = param.check(raw)
        except ValueError as error:
            raise StartupError(f"bad parameter: {error}") from None
    if node.get_parameter("use_sim_time").value:
        raise StartupError("use_sim_time is not supported: the node set stamps with the wall clock (no /clock)")
    for name in sorted(set(node._parameter_overrides) - set(by_name) - {"use_sim_time"}):
        close = difflib.get_close_matches(name, list(by_name), n=1)
        hint = f" (did you mean {close[0]}?)" if close else ""
        node.get_logger().warning(f"unknown parameter {name!r} ignored{hint}; known: {', '.join(sorted(by_name))}")

    def on_set(changes: list[Parameter]) -> SetParametersResult:
        checked = {}
        for change in changes:
            param = by_name.get(change.name)
            if param is None:
                continue  # use_sim_time and rclpy's own: rclpy checks them
            if not param.runtime:
                return SetParametersResult(successful=False, reason=f"{param.name} is fixed at start-up")
            try:
                checked[param.name] = param.check(change.value)
            except ValueError as error:
                return SetParametersResult(successful=False, reason=str(error))
        if any(change.name == "use_sim_time" and change.value for change in changes):
            return SetParametersResult(successful=False, reason="use_sim_time is not supported")
        for name, value in checked.items():
            if apply is not None:
                apply(name, value)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    return values
