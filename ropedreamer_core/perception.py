"""A rope from a perception system, brought to the model's rope: the perception front end.

A tracker gives N points along the rope, in order, at its own spacing, with noise of a few
millimetres, and sometimes numbered from the other end. The models take L points exactly one
link length apart (``DESIGN.md``: point i sits i link lengths from end 0). :func:`resample_rope`
turns the first into the second by arc length; :func:`resample_like` also undoes a numbering
flip against the previous frame.

Length. The model's rope is (L - 1) link lengths from its first to its last point. A perception
rope that also includes the far end of the last capsule, L link lengths long, is the same rope:
its last link is dropped. A rope whose polyline length differs from both by more than
``length_tolerance`` (relative) is refused with one line that names both lengths. Noise makes a
polyline longer than the rope (a wiggle per point): with sigma = 2 mm per axis and points 20 mm
apart about 2%, 10 mm apart about 8%; the default tolerance of 15% leaves room for that.
"""

from __future__ import annotations

import numpy as np
import torch

from ropedreamer_core.denoise import fit_chains, noise_estimate_m, smooth_ropes
from ropedreamer_core.pairing import HELD_POINT_TOLERANCE_M
from ropedreamer_core.plans import check_rope_state

CHAIN_FIT_RESIDUAL = 1.4
"""Largest RMS per axis a point-for-point chain fit may leave of a rope of L points, in units of
its estimated noise: 0.6 to 1.35 for the model's points with noise of 0.5 to 5 mm, 1.5 and more
for points spaced from 0.5 to 1.5 link lengths (docs/noise.md)."""
CAPSULE_END_RESIDUAL = 0.97
"""A rope of L points counts as one that includes the far capsule end (L links) when a chain of L
points spanning L links leaves less than this fraction of what the model's chain leaves. For the
model's points with noise the ratio is above 0.93 for 99 ropes in 100 at σ = 1 mm (about 1.0 at
5 mm); for ropes with the capsule end it is at most 0.91 at σ = 1 mm and 0.97 at 2 mm (at 5 mm
the two overlap, and either fit is about as near the rope as the other)."""
DEFAULT_LENGTH_TOLERANCE = 0.15
"""Relative length difference accepted by :func:`resample_rope` (see the module docstring)."""
MIN_POINTS = 2
"""Fewest distinct points a perception rope may have (a polyline needs two)."""


def polyline_length_m(points: np.ndarray) -> float:
    """Length [m] of the polyline through ``points`` ``(N, 3)`` [m]."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def resample_rope(
    points: np.ndarray,
    n_points: int,
    link_length_m: float,
    length_tolerance: float = DEFAULT_LENGTH_TOLERANCE,
) -> np.ndarray:
    """The model's rope ``(L, 3)`` [m] of a perception rope ``points`` ``(N, 3)`` [m] in order.

    Points are placed at equal arc lengths along the polyline through ``points`` (consecutive
    repeated points are dropped first, sensor noise smoothed by
    :func:`~ropedreamer_core.denoise.smooth_ropes`), from end 0 to the model rope's far end, then chained
    so that consecutive points are exactly ``link_length_m`` apart: point i + 1 is one link
    from point i towards its arc-length position. A rope of exactly L points is taken for the
    model's own points with noise and fitted point for point instead
    (:func:`~ropedreamer_core.denoise.fit_chains`, as the model input does), unless the fit
    leaves more of the points than their noise explains (then they were spaced otherwise) or
    clearly more than a fit of L points spanning L links (:data:`CAPSULE_END_RESIDUAL`: a rope
    that includes the far capsule end).
    ``ValueError`` (one line) for non-finite points, fewer than :data:`MIN_POINTS` distinct
    points, or a length off by more than ``length_tolerance`` from (L - 1) and from L link lengths.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"a perception rope is (N, 3) points, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("rope holds NaN or inf positions")
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], steps > 1e-9])  # repeated points carry no arc length
    points, steps = points[keep], steps[steps > 1e-9]
    if len(points) < MIN_POINTS:
        raise ValueError(f"a rope needs at least {MIN_POINTS} distinct points, got {len(points)}")
    observed = torch.from_numpy(points)
    points = smooth_ropes(observed).numpy()  # noise inflates the length
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    length = float(steps.sum())
    links = _links_spanned(length, n_points, link_length_m, length_tolerance)
    if len(observed) == n_points:  # the model's points with noise, or points spaced otherwise
        fitted = fit_chains(observed, link_length_m)
        if _fits_its_noise(fitted, observed, link_length_m):
            spanning_all = fit_chains(observed, link_length_m * n_points / (n_points - 1))  # with the far capsule end
            if _residual_m(spanning_all, observed) >= CAPSULE_END_RESIDUAL * _residual_m(fitted, observed):
                return fitted.numpy()
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    targets = np.linspace(0.0, length * (n_points - 1) / links, n_points)
    placed = np.stack([np.interp(targets, arc, points[:, axis]) for axis in range(3)], axis=1)
    return _chain(placed, link_length_m)


def _residual_m(fitted: torch.Tensor, observed: torch.Tensor) -> float:
    """RMS per axis [m] of what ``fitted`` leaves of ``observed``, both ``(L, 3)`` [m]."""
    return float((fitted - observed).square().mean().sqrt())


def _fits_its_noise(fitted: torch.Tensor, observed: torch.Tensor, link_length_m: float) -> bool:
    """Whether a chain fitted point for point is one (links within 1 µm of ``link_length_m``: a
    rope too clean to fit comes back as it was) and leaves of ``observed (L, 3)`` [m] no more than
    its estimated noise explains (:data:`CHAIN_FIT_RESIDUAL`); points at another spacing leave more."""
    links = torch.linalg.vector_norm(fitted.diff(dim=0), dim=-1)
    if float((links - link_length_m).abs().max()) > 1e-6:
        return False
    return _residual_m(fitted, observed) <= CHAIN_FIT_RESIDUAL * float(noise_estimate_m(observed)) + 1e-9


def _links_spanned(length_m: float, n_points: int, link_length_m: float, tolerance: float) -> int:
    """How many link lengths the polyline spans: L - 1, or L (it includes the far capsule end)."""
    candidates = (n_points - 1, n_points)
    errors = [abs(length_m / (links * link_length_m) - 1.0) for links in candidates]
    best = int(np.argmin(errors))
    if errors[best] > tolerance:
        model_mm = 1e3 * (n_points - 1) * link_length_m
        raise ValueError(
            f"the rope is {1e3 * length_m:.0f} mm long, the model's {model_mm:.0f} mm "
            f"({n_points} points {1e3 * link_length_m:g} mm apart; tolerance {100 * tolerance:.0f}%)"
        )
    return candidates[best]


def _chain(placed: np.ndarray, link_length_m: float) -> np.ndarray:
    """``placed`` ``(L, 3)`` moved so that consecutive points are exactly one link apart."""
    rope = np.empty_like(placed)
    rope[0] = placed[0]
    for i in range(1, len(placed)):
        towards = placed[i] - rope[i - 1]
        norm = np.linalg.norm(towards)
        if norm > 1e-12:
            direction = towards / norm
        else:  # the target is this point: continue the previous link (or along x at the first)
            direction = (rope[i - 1] - rope[i - 2]) / link_length_m if i > 1 else np.array([1.0, 0.0, 0.0])
        rope[i] = rope[i - 1] + link_length_m * direction
    return rope


def resample_like(
    points: np.ndarray,
    previous: np.ndarray | None,
    n_points: int,
    link_length_m: float,
    length_tolerance: float = DEFAULT_LENGTH_TOLERANCE,
    new_rope_distance_m: float = float("inf"),
) -> tuple[np.ndarray, bool]:
    """:func:`resample_rope` of ``points``, numbered as the ``previous`` model rope ``(L, 3)`` was.

    Returns the rope and whether the perception numbered it from the other end this time. Both
    numberings are resampled (from each end of the polyline) and the one whose mean point
    distance to ``previous`` is smaller is kept: between two frames of one rope, which moves by
    at most an action's displacement, the right numbering is the closer one. With ``previous``
    None, or when both numberings are farther than ``new_rope_distance_m`` [m] from it (another
    rope, or the same one reset: the distances say nothing about the numbering then), the
    perception's numbering is kept. After a reversal segment u of the perception's numbering is
    segment L - 1 - u of the model's.
    """
    rope = resample_rope(points, n_points, link_length_m, length_tolerance)
    if previous is None:
        return rope, False
    reversed_rope = resample_rope(np.asarray(points)[::-1], n_points, link_length_m, length_tolerance)
    kept = mean_distance_m(rope, previous)
    flipped = mean_distance_m(reversed_rope, previous)
    return (reversed_rope, True) if flipped < min(kept, new_rope_distance_m) else (rope, False)


NEW_ROPE_DISTANCE_M = 0.12
"""Mean point distance [m], beyond the executed actions' displacements since the last frame, at
which a frame in both numberings counts as a new rope for the numbering (:func:`resample_like`):
the tracker's numbering is kept. One action moves the rope's points by at most about its
displacement on average (at most 51 mm for the data's 50 mm moves, 12 held-out trajectories),
while the first rope of another trajectory lies at least 167 mm from the last rope of the one
before (both numberings, the same 12 trajectories). Measured on the paper's 690 mm rope: for a
much shorter rope both numberings of another rope lie closer, and the rule seldom applies."""
SETTLE_TOLERANCE_M = 0.020
"""Largest :func:`settle_distance_m` [m] between two frames of one settled rope. With 2 mm of noise
per axis two frames of one rope are about 8 mm apart by that measure; an action moves the held
point 50 mm and its neighbours nearly as far, about 40 mm by that measure, even when the rest of
the rope stays put (so a mean over all points, often under 8 mm, cannot tell them apart)."""
UNSETTLED_FRAMES = 20
"""Frames in a row without a settled rope after which :attr:`PerceptionFrontEnd.unsettled` says so."""
SETTLE_POINTS = 5
"""How many of the most-moved points :func:`settle_distance_m` averages."""
SETTLE_FRAMES = 2
"""Frames of one settled rope that make it a state: a frame taken while the rope moves has no
second frame that agrees with it, so it never becomes one."""


def mean_distance_m(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance [m] between corresponding points of two ropes ``(L, 3)`` [m]."""
    return float(np.linalg.norm(a - b, axis=1).mean())


def settle_distance_m(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance [m] of the :data:`SETTLE_POINTS` points that moved most between two ropes ``(L, 3)``."""
    distances = np.linalg.norm(a - b, axis=1)
    return float(np.sort(distances)[-SETTLE_POINTS:].mean())


class PerceptionFrontEnd:
    """Frames of a tracked rope in, states of the model's rope out (one per settled rope).

    Feed every frame to :meth:`add_frame`, in arrival order. Each frame is resampled onto the
    model's rope (:func:`resample_like`, numbered as the frame before it; a frame farther than
    :data:`NEW_ROPE_DISTANCE_M`, plus the gripper moves reported since, from that one in both
    numberings, a rope reset or another rope, keeps the tracker's numbering). Consecutive
    frames within ``settle_tolerance_m`` (:func:`settle_distance_m`) of the first frame of their group
    show one settled rope (an executed action in between, :meth:`action_executed`, begins a new
    group whatever the distance); once ``settle_frames`` of them arrived, their mean (chained to exact
    link lengths: the noise averaged down) is the rope's state, returned with the stamp of the
    frame that completed it. Every later frame of the group returns that same state with its own
    stamp (a republished state: :class:`~ropedreamer_core.pairing.Pairing` takes it as a refresh),
    so the pairing sees exactly one change per settled rope, however many frames the perception
    sends. ``ValueError`` (one line) for a frame :func:`resample_rope` refuses.
    """

    def __init__(
        self,
        n_points: int,
        link_length_m: float,
        length_tolerance: float = DEFAULT_LENGTH_TOLERANCE,
        settle_tolerance_m: float = SETTLE_TOLERANCE_M,
        settle_frames: int = SETTLE_FRAMES,
    ):
        if settle_frames < 1:
            raise ValueError(f"settle_frames must be at least 1, got {settle_frames}")
        self.n_points, self.link_length_m = n_points, link_length_m
        self.length_tolerance, self.settle_tolerance_m, self.settle_frames = (
            length_tolerance,
            settle_tolerance_m,
            settle_frames,
        )
        self._group: list[np.ndarray] = []  # resampled frames of the current (maybe settled) rope
        self._acted = False  # an action was executed since the group began: the next frame begins another
        self._state: np.ndarray | None = None  # the current group's state, once settled
        self._reference: np.ndarray | None = None  # the newest rope, for the numbering
        self._moved_m = 0.0  # how far the executed actions since the newest frame moved the gripper
        self.frames = 0
        self._unsettled_run = 0  # frames in a row that made no state
        self.flips = 0
        """Frames numbered from the other end than the frame before them (and turned round)."""

    def add_frame(self, points: np.ndarray, stamp: object) -> tuple[np.ndarray, object] | None:
        """A frame ``(N, 3)`` [m] stamped ``stamp``: the state ``(L, 3)`` [m] and stamp it makes, or None."""
        new_rope_m = NEW_ROPE_DISTANCE_M + self._moved_m
        rope, flipped = resample_like(
            points, self._reference, self.n_points, self.link_length_m, self.length_tolerance, new_rope_m
        )
        self._moved_m = 0.0
        self.frames += 1
        self.flips += flipped
        self._reference = rope
        if self._group and not self._acted and settle_distance_m(rope, self._group[0]) <= self.settle_tolerance_m:
            self._group.append(rope)
        else:  # the rope moved, or an action was executed: a new group
            self._group, self._state, self._acted = [rope], None, False
        if self._state is None and len(self._group) >= self.settle_frames:
            self._state = _chain(np.mean(self._group, axis=0), self.link_length_m)
        self._unsettled_run = 0 if self._state is not None else self._unsettled_run + 1
        return None if self._state is None else (self._state, stamp)

    @property
    def reference(self) -> np.ndarray | None:
        """The newest rope ``(L, 3)`` [m] made of a frame, in the model's numbering (None before any)."""
        return self._reference

    def action_executed(self, action: np.ndarray) -> None:
        """An executed action ``[segment, dx, dy]`` ([m]) arrived: the next frame shows the rope after
        it (a new group), however little the action moved the rope (less than
        ``settle_tolerance_m``, say), and may lie as much farther from the last one before it
        counts as a new rope (:data:`NEW_ROPE_DISTANCE_M`)."""
        self._acted = True
        self._moved_m += float(np.hypot(action[1], action[2]))

    @property
    def unsettled(self) -> str | None:
        """A warning every :data:`UNSETTLED_FRAMES` frames in a row that made no state, else None."""
        if self._unsettled_run == 0 or self._unsettled_run % UNSETTLED_FRAMES:
            return None
        return (
            f"{self._unsettled_run} rope frames in a row without {self.settle_frames} that agree (within "
            f"{1e3 * self.settle_tolerance_m:g} mm): two ropes interleaved, a rope that never settles, "
            "or too much noise?"
        )


ROPE_INPUTS = ("auto", "exact", "perception")
"""How a node takes the ropes it receives (:class:`RopeInput`)."""
EXACT_LINK_TOLERANCE = 0.01
"""Relative link-length error up to which ``auto`` takes a rope of L points as exact (a
simulator's or an exact tracker's): its points are used as they are."""
PERCEPTION_HELD_POINT_TOLERANCE_M = 0.012
"""The held-point check's tolerance [m] for perceived ropes, chosen on 4 trajectories of another
seed than the ones reported (2 mm of noise, 36 points, 3 frames per settled rope, 10% renumbered;
steps paired of 400 / mis-paired / dropped): 4 mm 300 / 3 / 200, 6 mm 379 / 1 / 42, 8 mm
393 / 0 / 14, 10 mm 399 / 0 / 2, 12 mm 400 / 0 / 0. Measured by ``ropedreamer pairing-eval``."""


class RopeInput:
    """The ropes a node receives, as the model's ropes: exact ones as they are, others perceived.

    ``mode`` (one of :data:`ROPE_INPUTS`): ``exact`` takes ropes of exactly L points within
    ``link_tolerance`` of the link length (:func:`~ropedreamer_core.plans.check_rope_state`) and
    refuses others; ``perception`` sends every rope through a :class:`PerceptionFrontEnd`;
    ``auto`` takes a rope of L points within :data:`EXACT_LINK_TOLERANCE` as exact and sends
    every other rope through the front end. :meth:`state` returns the state a rope makes (or
    None: a frame of a rope that has not settled yet, or a state already made) and whether it
    was perceived; ``ValueError`` (one line) for a rope neither path takes.
    """

    def __init__(
        self,
        n_points: int,
        link_length_m: float,
        mode: str = "auto",
        link_tolerance: float = 0.1,
        length_tolerance: float = DEFAULT_LENGTH_TOLERANCE,
        settle_frames: int = SETTLE_FRAMES,
        settle_tolerance_m: float = SETTLE_TOLERANCE_M,
    ):
        if mode not in ROPE_INPUTS:
            raise ValueError(f"rope input must be one of {', '.join(ROPE_INPUTS)}, got {mode!r}")
        self.n_points, self.link_length_m, self.mode, self.link_tolerance = (
            n_points,
            link_length_m,
            mode,
            link_tolerance,
        )
        self.front_end = PerceptionFrontEnd(
            n_points, link_length_m, length_tolerance, settle_tolerance_m, settle_frames
        )

    def _exact(self, points: np.ndarray, tolerance: float) -> np.ndarray:
        return check_rope_state(points, self.n_points, self.link_length_m, tolerance)

    def _is_exact(self, points: np.ndarray) -> bool:
        try:
            self._exact(points, EXACT_LINK_TOLERANCE)
        except ValueError:
            return False
        return True

    def state(self, points: np.ndarray, stamp: object) -> tuple[tuple[np.ndarray, object] | None, bool]:
        """The ``(rope (L, 3) [m], stamp)`` a rope ``points`` ``(N, 3)`` [m] makes, or None; and whether perceived."""
        points = np.asarray(points, dtype=np.float64)
        if self.mode == "exact":
            return (self._exact(points, self.link_tolerance), stamp), False
        if self.mode == "auto" and self._is_exact(points):
            return (points, stamp), False
        return self.front_end.add_frame(points, stamp), True

    @classmethod
    def from_settings(cls, n_points: int, link_length_m: float, settings, link_tolerance: float) -> RopeInput:
        """From a node's :class:`~ropedreamer_core.node_settings.RopeInputSettings` and ``link_tolerance``."""
        return cls(
            n_points,
            link_length_m,
            settings.rope_input,
            link_tolerance,
            settings.length_tolerance,
            settle_frames=settings.perception_frames,
        )

    def into(self, history, points: np.ndarray, stamp: object) -> tuple[list[str] | None, str | None]:
        """Hand the state ``points`` make to ``history`` (an :class:`~ropedreamer_core.history.ObservationHistory`).

        Returns the history's notes (None when the rope made no state yet) and a warning about
        frames that never settle (or None). The held-point tolerance follows the rope: 12 mm for a
        perceived one, 4 mm for an exact one.
        """
        made, perceived = self.state(points, stamp)
        history.held_point_tolerance_m = PERCEPTION_HELD_POINT_TOLERANCE_M if perceived else HELD_POINT_TOLERANCE_M
        if made is None:
            return None, self.front_end.unsettled
        return history.add_state(*made), None

    def goal(self, points: np.ndarray) -> np.ndarray:
        """A goal rope ``(N, 3)`` [m] as the model's rope ``(L, 3)`` [m] (one frame: no settling),
        numbered as the nearer of its two numberings to the newest rope: a goal may lie far from
        the rope, but the robot is to reach it, so the nearer numbering is the likelier."""
        points = np.asarray(points, dtype=np.float64)
        if self.mode == "exact":
            return self._exact(points, self.link_tolerance)
        if self.mode == "auto" and self._is_exact(points):
            return points
        reference = self.front_end.reference  # numbered as the states are
        return resample_like(points, reference, self.n_points, self.link_length_m, self.front_end.length_tolerance)[0]
