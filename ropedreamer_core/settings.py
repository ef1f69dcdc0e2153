"""Settings defined once, as dataclass fields, and what is made of them: command-line flags, the
ROS nodes' parameter records and their section of ``config/ropedreamer.yaml``.

A settings dataclass marks each setting with :func:`setting`: its default, a description (with
units), an optional inclusive range ``low``/``high`` or list of ``choices``, and whether a ROS
node may change it while it runs. Its other fields are internals (not offered), or settings
dataclasses themselves, whose settings are offered under their own names beside the outer ones
(the planner node's settings hold the CEM planner's: ``samples``, not ``cem.samples``).

- :func:`add_arguments` and :func:`given`: ``--name-with-dashes`` flags, range-checked, and the
  values a command line gave;
- :func:`ros_params`: the :class:`Param` records a node declares (``ropedreamer_ros.parameters``);
- :func:`yaml_section`: a node's section of a ROS parameter file;
- :func:`markdown_table`: a node's parameters as a Markdown table (``docs/ros.md``);
- :func:`build`: the dataclass from a flat mapping of setting names to values (unknown names
  refused);
- :func:`check_settings`: the ranges and choices, for a dataclass's ``__post_init__``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import types
import typing
from typing import Any, Iterable, Mapping

REQUIRED: Any = dataclasses.MISSING
"""The ``default`` of a setting that has none (a required flag)."""
_KEY = "ropedreamer_setting"
_SCALARS = (bool, int, float, str)


def out_of_range(
    value: object, low: float | None = None, high: float | None = None, choices: tuple[str, ...] = ()
) -> str | None:
    """Why ``value`` is outside ``[low, high]`` or not one of ``choices`` (``"must be at least 1,
    got 0"``); None when it is inside."""
    if low is not None and value < low:
        return f"must be at least {low:g}, got {value}"
    if high is not None and value > high:
        return f"must be at most {high:g}, got {value}"
    if choices and value not in choices:
        return f"must be one of {', '.join(choices)}, got {value!r}"
    return None


@dataclasses.dataclass(frozen=True)
class Param:
    """One ROS node parameter: ``default`` fixes its type; ``low``/``high`` bound numbers (inclusive)."""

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
        """``value`` as this parameter's type; ``ValueError`` with the reason when it is not one.

        An integer is taken for a floating-point parameter (``-p state_rate_hz:=2``)."""
        kind = type(self.default)
        if kind is float and type(value) is int:
            value = float(value)
        if type(value) is not kind:
            raise ValueError(f"{self.name} must be {kind.__name__}, got {value!r}")
        reason = out_of_range(value, self.low, self.high, self.choices) if kind is not bool else None
        if reason:
            raise ValueError(f"{self.name} {reason}")
        return value

    @property
    def options(self) -> str:
        """``" (fast or eager)"`` for a parameter with choices, else empty."""
        return f" ({' or '.join(self.choices)})" if self.choices else ""


@dataclasses.dataclass(frozen=True)
class Setting:
    """What :func:`setting` records about a field (its name, type and default are the field's)."""

    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    runtime: bool = False
    flag: str | None = None
    """The command-line name (``--<flag>``) when it is not the field's name."""


def setting(
    default: Any,
    description: str,
    low: float | None = None,
    high: float | None = None,
    choices: Iterable[str] = (),
    runtime: bool = False,
    flag: str | None = None,
) -> Any:
    """A dataclass field that is a setting (module docstring); ``default`` :data:`REQUIRED`: none.

    ``runtime``: a ROS node may change it while it runs; ``flag``: its command-line name, when
    that is not the field's name with dashes."""
    record = Setting(description, low, high, tuple(choices), runtime, flag)
    return dataclasses.field(default=default, metadata={_KEY: record})


@dataclasses.dataclass(frozen=True)
class _Entry:
    """One setting of a (possibly nested) settings dataclass."""

    name: str
    kind: type
    default: Any
    setting: Setting

    @property
    def flag(self) -> str:
        return "--" + (self.setting.flag or self.name).replace("_", "-")


def _scalar(hint: Any) -> type | None:
    """``int`` for ``int`` and ``int | None``; None for anything else."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        kinds = [arg for arg in typing.get_args(hint) if arg is not type(None)]
        hint = kinds[0] if len(kinds) == 1 else None
    return hint if hint in _SCALARS else None


def _nested_default(field: dataclasses.Field) -> Any:
    return field.default_factory() if field.default_factory is not dataclasses.MISSING else field.default


def _is_nested(field: dataclasses.Field, hint: Any) -> bool:
    """A field holding a settings dataclass whose settings are offered beside the outer ones."""
    return _KEY not in field.metadata and dataclasses.is_dataclass(hint) and bool(_entries(hint))


def _entries(cls: type, defaults: Any = None) -> list[_Entry]:
    """The settings of ``cls`` and of its nested settings dataclasses, in field order; defaults
    from ``defaults`` (an instance) when given."""
    hints = typing.get_type_hints(cls)
    entries: list[_Entry] = []
    for field in dataclasses.fields(cls):
        hint = hints[field.name]
        record = field.metadata.get(_KEY)
        if record is not None:
            kind = _scalar(hint)
            if kind is None:
                raise TypeError(f"setting {cls.__name__}.{field.name} is a {hint}, not a bool, int, float or str")
            default = field.default if defaults is None else getattr(defaults, field.name)
            entries.append(_Entry(field.name, kind, default, record))
        elif _is_nested(field, hint):
            base = _nested_default(field) if defaults is None else getattr(defaults, field.name)
            entries.extend(_entries(hint, base))
    names = [entry.name for entry in entries]
    if len(set(names)) != len(names):
        raise TypeError(f"{cls.__name__} has settings of the same name: {', '.join(sorted(names))}")
    return entries


def _chosen(cls: type, only: Iterable[str] | None) -> list[_Entry]:
    entries = _entries(cls)
    if only is None:
        return entries
    wanted = set(only)
    unknown = wanted - {entry.name for entry in entries}
    if unknown:
        raise TypeError(f"{cls.__name__} has no setting {', '.join(sorted(unknown))}")
    return [entry for entry in entries if entry.name in wanted]


# ------------------------------------------------------------------------------ command line
def _default_text(default: Any) -> str:
    if default is REQUIRED or default is None or default == "":
        return ""
    if isinstance(default, bool):
        return f" (default {'on' if default else 'off'})"
    return f" (default {default:g})" if isinstance(default, float) else f" (default {default})"


def _parser(entry: _Entry):
    """The argparse ``type`` of ``entry``: the value, or a one-line reason it is refused."""
    kind, s = entry.kind, entry.setting

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if kind is int else 'a number'}, got {text!r}"
            ) from None
        if kind is float and math.isnan(value):
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}")
        reason = out_of_range(value, s.low, s.high, s.choices)
        if reason:
            raise argparse.ArgumentTypeError(reason)
        return value

    parse.__name__ = kind.__name__
    return parse


def add_arguments(
    parser: argparse.ArgumentParser,
    cls: type,
    only: Iterable[str] | None = None,
    defaults: Mapping[str, Any] | None = None,
    unset: bool = False,
) -> None:
    """Add a ``--name-with-dashes`` flag per setting of ``cls`` (``only``: just these; ``defaults``:
    other defaults than the dataclass's), its help the description and the default, its value
    checked against the range and choices (exit 2 with the reason). ``unset``: a flag that is not
    given leaves its setting out of the namespace, for settings that something else (a preset)
    sets first; :func:`given` collects the values either way."""
    for entry in _chosen(cls, only):
        s = entry.setting
        default = (defaults or {}).get(entry.name, entry.default)
        text = s.description
        options: dict[str, Any] = {"dest": entry.name}
        if entry.kind is bool:
            options["action"] = argparse.BooleanOptionalAction
        else:
            options["type"] = _parser(entry)
            if s.choices and len(s.choices) <= 4:
                options["metavar"] = "{" + ",".join(s.choices) + "}"
            else:
                options["metavar"] = (s.flag or entry.name).replace("-", "_").upper()
                text += f" (one of {', '.join(s.choices)})" if s.choices else ""
        if default is REQUIRED:
            options["required"] = True
        else:
            options["default"] = argparse.SUPPRESS if unset else default
        parser.add_argument(entry.flag, help=(text + _default_text(default)).replace("%", "%%"), **options)


def given(args: argparse.Namespace, cls: type, only: Iterable[str] | None = None) -> dict[str, Any]:
    """The values of ``cls``'s settings in ``args`` (those :func:`add_arguments` added), by name."""
    return {entry.name: getattr(args, entry.name) for entry in _chosen(cls, only) if hasattr(args, entry.name)}


# ------------------------------------------------------------------------------------- ROS
def ros_params(cls: type) -> list[Param]:
    """The parameters a ROS node with the settings ``cls`` declares, in field order."""
    params = []
    for entry in _entries(cls):
        if entry.default is REQUIRED or entry.default is None:
            raise TypeError(f"setting {entry.name} of {cls.__name__} has no default, a node parameter needs one")
        s = entry.setting
        params.append(Param(entry.name, entry.kind(entry.default), s.description, s.low, s.high, s.runtime, s.choices))
    return params


_PLAIN = re.compile(r"[A-Za-z_][A-Za-z0-9_./-]*")
_YAML_WORDS = {"true", "false", "yes", "no", "on", "off", "y", "n", "null"}


def _yaml_scalar(value: bool | int | float | str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        text = repr(value)
        return text if "." in text else text.replace("e", ".0e")  # 1e-05 -> 1.0e-05, a float in YAML
    if isinstance(value, int):
        return str(value)
    if _PLAIN.fullmatch(value) and value.lower() not in _YAML_WORDS:
        return value
    return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'


def yaml_section(node: str, cls: type) -> str:
    """The ``node:`` section of a ROS parameter file: every parameter of :func:`ros_params` at its
    default, with its description (and ``(runtime)`` when it may change while the node runs)."""
    rows = [
        (f"    {p.name}: {_yaml_scalar(p.default)}", p.description + p.options + (" (runtime)" if p.runtime else ""))
        for p in ros_params(cls)
    ]
    width = max(len(row) for row, _ in rows) + 2
    return "".join([f"{node}:\n", "  ros__parameters:\n", *(f"{row.ljust(width)}# {note}\n" for row, note in rows)])


def _markdown_value(value: bool | int | float | str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'`"{value}"`' if value else '`""`'
    return f"`{value:g}`" if isinstance(value, float) else f"`{value}`"


def _accepted(p: Param) -> str:
    if p.choices:
        return " or ".join(f"`{choice}`" for choice in p.choices)
    if isinstance(p.default, bool) or (p.low is None and p.high is None):
        return ""
    if p.low is not None and p.high is not None:
        return f"{p.low:g} to {p.high:g}"
    return f"≥ {p.low:g}" if p.low is not None else f"≤ {p.high:g}"


def markdown_table(cls: type) -> str:
    """The parameters of :func:`ros_params` as a Markdown table: name, default, accepted values
    (inclusive range or choices), whether it may change while the node runs, description."""
    rows = [
        f"| `{p.name}` | {_markdown_value(p.default)} | {_accepted(p)} | {'yes' if p.runtime else ''} "
        f"| {p.description.replace('|', '/')} |\n"
        for p in ros_params(cls)
    ]
    return "| parameter | default | accepted | at runtime | description |\n|---|---|---|---|---|\n" + "".join(rows)


# ------------------------------------------------------------------------------ dataclasses
def build(cls: type, values: Mapping[str, Any]) -> Any:
    """``cls`` with ``values`` by name (its own fields, and the settings of its nested settings
    dataclasses) and the defaults of the rest; ``ValueError`` for a name that is neither."""
    known = {field.name for field in dataclasses.fields(cls)} | {entry.name for entry in _entries(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} setting {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    return _build(cls, values, None)


def _build(cls: type, values: Mapping[str, Any], base: Any) -> Any:
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for field in dataclasses.fields(cls):
        if field.name in values:
            kwargs[field.name] = values[field.name]
        elif _is_nested(field, hints[field.name]):
            inner = {entry.name for entry in _entries(hints[field.name])}
            mine = {name: value for name, value in values.items() if name in inner}
            if mine:
                inner_base = _nested_default(field) if base is None else getattr(base, field.name)
                kwargs[field.name] = _build(hints[field.name], mine, inner_base)
    return cls(**kwargs) if base is None else dataclasses.replace(base, **kwargs)


def check_settings(instance: Any) -> None:
    """Raise ``ValueError`` (``"samples must be at least 2, got 1"``) for the first of
    ``instance``'s own settings outside its range or choices (None passes)."""
    for field in dataclasses.fields(instance):
        record = field.metadata.get(_KEY)
        value = getattr(instance, field.name)
        if record is not None and value is not None and not isinstance(value, bool):
            reason = out_of_range(value, record.low, record.high, record.choices)
            if reason:
                raise ValueError(f"{field.name} {reason}")
