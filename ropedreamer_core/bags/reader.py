"""Reading rope bags (rosbag2 MCAP) back into arrays, without ROS.

Records are streamed with the ``mcap`` library, so a bag whose recorder was killed before it
closed the file (no summary, a cut-off last chunk) still reads as far as its data goes; the
result says so in ``warnings``. Messages are decoded with the core's CDR codecs.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
from mcap import records
from mcap.stream_reader import StreamReader

from ropedreamer_core.messages.codec import ForecastData, Stamp, decode_float64_multiarray, decode_forecast, decode_pose_array

STATE, EXECUTED, FORECAST = "/rope/state", "/rope/executed_action", "/rope/forecast"
NEEDED = (STATE, EXECUTED)


@dataclasses.dataclass
class RopeBag:
    """The rope topics of one bag in log-time order; times are receive times [ns]."""

    path: str
    states: list[tuple[int, Stamp, np.ndarray]] = dataclasses.field(default_factory=list)
    """``(log_time_ns, header stamp, positions (L, 3) [m])``"""
    executed: list[tuple[int, np.ndarray]] = dataclasses.field(default_factory=list)
    """``(log_time_ns, action [segment, dx, dy])``"""
    forecasts: list[tuple[int, ForecastData]] = dataclasses.field(default_factory=list)
    warnings: list[str] = dataclasses.field(default_factory=list)
    topics: set[str] = dataclasses.field(default_factory=set)


def mcap_files(path: str | os.PathLike) -> list[Path]:
    """The ``.mcap`` files of a bag directory (or the file itself)."""
    path = Path(path)
    if path.is_file():
        files = [path]
    elif path.is_dir():
        files = sorted(path.glob("*.mcap"))
    else:
        raise FileNotFoundError(f"bag {path} does not exist")
    if not files:
        raise ValueError(f"{path} is not a bag: it holds no .mcap file")
    return files


def read_rope_bag(path: str | os.PathLike) -> RopeBag:
    """All rope messages of the bag at ``path``; raises ``ValueError`` for files that are not MCAP."""
    bag = RopeBag(str(path))
    for file in mcap_files(path):
        _read_file(file, bag)
    for name in ("states", "executed", "forecasts"):
        getattr(bag, name).sort(key=lambda item: item[0])
    return bag


def _read_file(file: Path, bag: RopeBag) -> None:
    channels: dict[int, str] = {}
    count = 0
    with open(file, "rb") as f:
        if f.read(8) != b"\x89MCAP0\r\n":
            raise ValueError(f"{file} is not an MCAP file")
        f.seek(0)
        try:
            for record in StreamReader(f).records:
                if isinstance(record, records.Channel):
                    channels[record.id] = record.topic
                    bag.topics.add(record.topic)
                elif isinstance(record, records.Message):
                    count += 1
                    _add_message(bag, channels.get(record.channel_id, ""), record.log_time, record.data)
        except Exception as error:  # a cut-off chunk or record: keep what was read
            bag.warnings.append(f"{file.name}: data ends early after {count} messages ({type(error).__name__}: {error}); the recorder was probably killed before closing it")


def _add_message(bag: RopeBag, topic: str, time_ns: int, data: bytes) -> None:
    try:
        if topic == STATE:
            state = decode_pose_array(data)
            bag.states.append((time_ns, state.stamp, state.positions))
        elif topic == EXECUTED:
            bag.executed.append((time_ns, decode_float64_multiarray(data)[1]))
        elif topic == FORECAST:
            bag.forecasts.append((time_ns, decode_forecast(data)))
    except ValueError as error:
        bag.warnings.append(f"{topic} message at {time_ns} ns undecodable: {error}")


PAIRING_SLACK_NS = 5_000_000
"""An executed action may be received up to 5 ms after the state it produced (the two topics
are delivered by separate subscriptions, in either order)."""


@dataclasses.dataclass(frozen=True)
class Transitions:
    """Consecutive runs of (state, action, state, ...) recovered from a bag.

    ``runs`` holds ``(states (n+1, L, 3), actions (n, 3), stamps)`` per run; ``dropped`` counts
    transitions that could not be paired; ``report`` says what happened where."""

    runs: list[tuple[np.ndarray, np.ndarray, list[Stamp]]]
    dropped: int
    report: list[str]


def pair_transitions(bag: RopeBag) -> Transitions:
    """Pair executed actions with the state changes they caused.

    The sim republishes its current state at a fixed rate, byte-identical while the rope rests;
    a *change* of the state is a transition. Each change is paired with the one executed action
    received before it (or at most :data:`PAIRING_SLACK_NS` after it) and after the previous
    change. A change without an action (a gap in the recording, a sim reset), a second action
    for the same change, or a change of rope size cuts the run there; the transition is dropped
    and reported, never mis-paired.
    """
    missing = [topic for topic in NEEDED if topic not in bag.topics]
    if missing:
        raise ValueError(f"{bag.path} lacks the topic(s) {', '.join(missing)} needed to recover transitions")
    changes: list[tuple[int, Stamp, np.ndarray]] = []
    for time_ns, stamp, positions in bag.states:
        if not changes or positions.shape != changes[-1][2].shape or not np.array_equal(positions, changes[-1][2]):
            changes.append((time_ns, stamp, positions))
    # actions[j] -> index of the change it produced
    assigned: dict[int, list[np.ndarray]] = {}
    report: list[str] = []
    dropped = 0
    change_times = np.array([c[0] for c in changes], dtype=np.int64)
    for time_ns, action in bag.executed:
        index = int(np.searchsorted(change_times, time_ns - PAIRING_SLACK_NS, side="left"))
        if index == 0 or index >= len(changes):
            dropped += 1
            report.append(f"{time_ns} ns: executed action with no state change {'before' if index == 0 else 'after'} it; dropped")
            continue
        assigned.setdefault(index, []).append(action.reshape(3))
    runs: list[tuple[np.ndarray, np.ndarray, list[Stamp]]] = []
    states, stamps, actions = [changes[0][2]] if changes else [], [changes[0][1]] if changes else [], []

    def cut(index: int) -> None:
        nonlocal states, stamps, actions
        if actions:
            runs.append((np.stack(states), np.stack(actions), stamps))
        states, stamps, actions = [changes[index][2]], [changes[index][1]], []

    for index in range(1, len(changes)):
        time_ns, stamp, positions = changes[index]
        paired = assigned.get(index, [])
        if positions.shape != states[-1].shape:
            report.append(f"{time_ns} ns: the rope changed from {len(states[-1])} to {len(positions)} points; new run")
            dropped += len(paired)
            cut(index)
        elif len(paired) != 1:
            dropped += max(1, len(paired))
            report.append(f"{time_ns} ns: a state change with {len(paired)} executed actions; transition dropped, run cut")
            cut(index)
        else:
            states.append(positions)
            stamps.append(stamp)
            actions.append(paired[0])
    if actions:
        runs.append((np.stack(states), np.stack(actions), stamps))
    return Transitions(runs, dropped, report)
