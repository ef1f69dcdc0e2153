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

from ropedreamer_core import interfaces
from ropedreamer_core.messages.codec import (
    ExecutedAction,
    ForecastData,
    Stamp,
    decode_executed_action,
    decode_forecast,
    decode_plan_record,
    decode_pose_array,
    decode_spread,
)
from ropedreamer_core.pairing import HELD_POINT_TOLERANCE_M, Dropped, Pairing, Refresh, Start, Step
from ropedreamer_core.perception import PERCEPTION_HELD_POINT_TOLERANCE_M, RopeInput

STATE, EXECUTED, FORECAST, FORECAST_PLAN, FORECAST_SPREAD = (
    t.resolved()
    for t in (
        interfaces.STATE,
        interfaces.EXECUTED_ACTION,
        interfaces.FORECAST,
        interfaces.FORECAST_PLAN,
        interfaces.FORECAST_SPREAD,
    )
)
NEEDED = (STATE, EXECUTED)


@dataclasses.dataclass
class RopeBag:
    """The rope topics of one bag in log-time order; times are receive times [ns]."""

    path: str
    states: list[tuple[int, Stamp, np.ndarray]] = dataclasses.field(default_factory=list)
    """``(log_time_ns, header stamp, positions (L, 3) [m])``"""
    executed: list[tuple[int, ExecutedAction]] = dataclasses.field(default_factory=list)
    """``(log_time_ns, executed action)``"""
    forecasts: list[tuple[int, ForecastData]] = dataclasses.field(default_factory=list)
    forecast_plans: list[tuple[int, str, Stamp, np.ndarray]] = dataclasses.field(default_factory=list)
    """``(log_time_ns, plan id, start stamp, plan (H, 3))`` of each forecast, where recorded"""
    forecast_spreads: list[tuple[int, str, Stamp, np.ndarray]] = dataclasses.field(default_factory=list)
    """``(log_time_ns, plan id, start stamp, 90% radius (H, L) [m])`` of each forecast, where the
    predictor published its spread"""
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
    for name in ("states", "executed", "forecasts", "forecast_plans", "forecast_spreads"):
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
            bag.warnings.append(
                f"{file.name}: data ends early after {count} messages ({type(error).__name__}: {error}); "
                "the recorder was probably killed before closing it"
            )


def _add_message(bag: RopeBag, topic: str, time_ns: int, data: bytes) -> None:
    try:
        if topic == STATE:
            state = decode_pose_array(data)
            bag.states.append((time_ns, state.stamp, state.positions))
        elif topic == EXECUTED:
            bag.executed.append((time_ns, decode_executed_action(data)[1]))
        elif topic == FORECAST:
            bag.forecasts.append((time_ns, decode_forecast(data)))
        elif topic == FORECAST_PLAN:
            bag.forecast_plans.append((time_ns, *decode_plan_record(data)))
        elif topic == FORECAST_SPREAD:
            bag.forecast_spreads.append((time_ns, *decode_spread(data)))
    except ValueError as error:
        bag.warnings.append(f"{topic} message at {time_ns} ns undecodable: {error}")


def plans_of_forecasts(bag: RopeBag) -> list[tuple[str, np.ndarray] | None]:
    """The ``(plan id, plan (H, 3))`` each of ``bag.forecasts`` answered, None where the bag
    holds no plan record for it (bags recorded before the predictor published them). The k-th
    record with a start stamp belongs to the k-th forecast with that stamp (the predictor
    publishes each record just before its forecast)."""
    records: dict[object, list[tuple[str, np.ndarray]]] = {}
    for _, identity, stamp, plan in bag.forecast_plans:
        records.setdefault(stamp, []).append((identity, plan))
    taken: dict[object, int] = {}
    found: list[tuple[str, np.ndarray] | None] = []
    for _, forecast in bag.forecasts:
        k = taken.get(forecast.stamp, 0)
        candidates = records.get(forecast.stamp, [])
        found.append(candidates[k] if k < len(candidates) else None)
        taken[forecast.stamp] = k + 1
    return found


@dataclasses.dataclass(frozen=True)
class Transitions:
    """Consecutive runs of (state, action, state, ...) recovered from a bag.

    ``runs`` holds ``(states (n+1, L, 3), actions (n, 3), stamps)`` per run; ``dropped`` counts
    transitions that could not be paired, ``resets`` the sim resets that cut a run; ``report``
    says what happened where."""

    runs: list[tuple[np.ndarray, np.ndarray, list[Stamp]]]
    dropped: int
    resets: int
    report: list[str]
    refreshed: dict[Stamp, Stamp] = dataclasses.field(default_factory=dict)
    """Later stamps of a run's state (a tracker's further frames of one settled rope, which the
    predictor stamps its forecasts with) -> the stamp the state has in ``runs``."""


def pair_transitions(bag: RopeBag, ropes: RopeInput | None = None) -> Transitions:
    """Pair executed actions with the state changes they caused, by the rule the predictor uses
    online (:mod:`ropedreamer_core.pairing`), fed with the messages in the order the recorder
    received them. A change that cannot be paired, a sim reset or a change of rope size cuts
    the run there; what cannot be paired is dropped and reported, never mis-paired.

    ``ropes``: the recorded ropes go through this :class:`~ropedreamer_core.perception.RopeInput`
    first, as the predictor's do (a tracker's N noisy points and several frames per settled
    rope become the model's L-point states); a frame it refuses is reported and skipped.
    """
    missing = [topic for topic in NEEDED if topic not in bag.topics]
    if missing:
        raise ValueError(f"{bag.path} lacks the topic(s) {', '.join(missing)} needed to recover transitions")
    arrivals = sorted(
        [(t, 0, k) for k, (t, _, _) in enumerate(bag.states)] + [(t, 1, k) for k, (t, _) in enumerate(bag.executed)]
    )
    pairing = Pairing()
    runs: list[tuple[np.ndarray, np.ndarray, list[Stamp]]] = []
    states: list[np.ndarray] = []
    stamps: list[Stamp] = []
    actions: list[np.ndarray] = []
    report: list[str] = []
    refreshed: dict[Stamp, Stamp] = {}
    dropped = resets = 0

    def close_run() -> None:
        if actions:
            runs.append((np.stack(states), np.stack(actions), stamps))

    def state_events(time_ns: int, points: np.ndarray, stamp: Stamp) -> list:
        if ropes is None:
            return pairing.add_state(points, stamp)
        try:
            made, perceived = ropes.state(points, stamp)
        except ValueError as error:
            report.append(f"{time_ns} ns: {error}; frame refused")
            return []
        pairing.held_point_tolerance_m = PERCEPTION_HELD_POINT_TOLERANCE_M if perceived else HELD_POINT_TOLERANCE_M
        return [] if made is None else pairing.add_state(*made)

    def settled():
        """``(receive time [ns], events)`` per message in arrival order, then the bag's end."""
        for time_ns, topic, k in arrivals:
            if topic == 0:
                yield time_ns, state_events(time_ns, bag.states[k][2], bag.states[k][1])
                continue
            if ropes is not None:
                ropes.front_end.action_executed(bag.executed[k][1].action)
            yield time_ns, pairing.add_action(bag.executed[k][1])
        yield (arrivals[-1][0] if arrivals else 0), pairing.flush()

    for time_ns, events in settled():
        for event in events:
            if isinstance(event, Step):
                states.append(event.positions)
                stamps.append(event.stamp)
                actions.append(event.action)
            elif isinstance(event, Start):
                close_run()
                states, stamps, actions = [event.positions], [event.stamp], []
                resets += event.reset
                if event.reason != "first state":
                    report.append(f"{time_ns} ns: {event.reason}; new run")
            elif isinstance(event, Dropped):
                dropped += 1
                report.append(f"{time_ns} ns: {event.reason}; dropped")
            elif isinstance(event, Refresh) and stamps and event.stamp != stamps[-1]:
                refreshed[event.stamp] = stamps[-1]
    close_run()
    return Transitions(runs, dropped, resets, report, refreshed)
