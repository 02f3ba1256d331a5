"""The learning phase (thesis section 5.3.3, Algorithm 4): build a segment map.

The operator drives in a turn-move manner. While the robot moves forward the teacher
tracks features with three sets: the current features ``S``, the tracked landmarks ``T``
and the map landmarks ``L``. For each tracked landmark the two nearest current features
are found; when the ratio test passes the landmark is updated (``k + 1``, last position
``v``, last distance ``g``) and the feature leaves ``S``; otherwise the landmark moves to
``L``. Features left in ``S`` start new tracks ``(e, 1, u, u, d, d)``. Stopping closes the
segment (``s = d``, ``L = L + T``); the odometric heading change of the next turn becomes
the next segment's ``alpha``.

``s`` is the distance at which the robot stopped: a stop (or turn) command closes the
segment at the next frame, which is the segment's last one (the robot moved since the
previous frame, and its camera sees the stopping point). Closing at the previous frame
would make ``s`` one frame's travel shorter than the taught leg, and every replayed
segment would end that much short.

:class:`Teacher` implements the :class:`~exanav.pipeline.navigator.Navigator` protocol: its
command is the operator's, and it records instead of steering.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from exanav.maps.landmarks import Route, Segment
from exanav.pipeline.landmarks.features import FeatureExtractor, Features, create
from exanav.pipeline.landmarks.matching import knn2
from exanav.pipeline.navigator import NavigatorOutput
from exanav.robot.odometry import wrap_angle
from exanav.robot.types import Command, Pose2D

__all__ = ["SegmentTracker", "TeachConfig", "Teacher"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TeachConfig:
    """Knobs of the learning phase.

    Attributes
    ----------
    ratio : float
        Ratio test of Algorithm 4 (0.8).
    min_detections : int
        Landmarks seen in fewer images are dropped when a segment closes (2). A landmark
        seen once has ``f == g`` and can only be predicted at one exact distance; the
        thesis keeps them, which only makes maps bigger.
    forward_speed_m_s : float
        Speed of the ``forward`` operator command [m/s] (0.15).
    turn_rate_rad_s : float
        Angular speed of the ``turn`` command [rad/s] (0.5).
    """

    ratio: float = 0.8
    min_detections: int = 2
    forward_speed_m_s: float = 0.15
    turn_rate_rad_s: float = 0.5

    def __post_init__(self) -> None:
        if not 0.0 < self.ratio <= 1.0:
            raise ValueError(f"ratio={self.ratio} must be in (0, 1] (the thesis uses 0.8)")
        if self.min_detections < 1:
            raise ValueError(f"min_detections={self.min_detections} must be >= 1")
        if not self.forward_speed_m_s > 0 or not self.turn_rate_rad_s > 0:
            raise ValueError(
                f"forward_speed_m_s={self.forward_speed_m_s} and "
                f"turn_rate_rad_s={self.turn_rate_rad_s} must be > 0"
            )


@dataclass
class _Tracks:
    """Columns of a landmark set (T or L)."""

    e: np.ndarray
    k: np.ndarray
    u: np.ndarray
    v: np.ndarray
    f: np.ndarray
    g: np.ndarray

    @classmethod
    def empty(cls, d: int, dtype: type) -> _Tracks:
        return cls(
            np.zeros((0, d), dtype),
            np.zeros(0, np.int32),
            np.zeros((0, 2), np.float32),
            np.zeros((0, 2), np.float32),
            np.zeros(0),
            np.zeros(0),
        )

    def __len__(self) -> int:
        return int(self.e.shape[0])

    def take(self, index: np.ndarray) -> _Tracks:
        return _Tracks(*(a[index] for a in (self.e, self.k, self.u, self.v, self.f, self.g)))

    def concat(self, other: _Tracks) -> _Tracks:
        return _Tracks(
            *(
                np.concatenate([a, b])
                for a, b in zip(
                    (self.e, self.k, self.u, self.v, self.f, self.g),
                    (other.e, other.k, other.u, other.v, other.f, other.g),
                    strict=True,
                )
            )
        )


class SegmentTracker:
    """Algorithm 4 for one segment: feed features with distances, then :meth:`close`.

    Parameters
    ----------
    descriptor_size : int
        D of the feature scheme.
    binary : bool
        Packed-bit descriptors (Hamming) or float (L2).
    ratio : float
        Ratio test (0.8).
    device : str, optional
        Warp device for binary matching; None uses OpenCV.
    """

    def __init__(
        self,
        descriptor_size: int,
        binary: bool = True,
        ratio: float = 0.8,
        *,
        device: str | None = None,
    ) -> None:
        self.binary = binary
        self.ratio = ratio
        self.device = device
        dtype = np.uint8 if binary else np.float32
        self.tracked = _Tracks.empty(descriptor_size, dtype)
        self.mapped = _Tracks.empty(descriptor_size, dtype)
        self.distance_m = 0.0
        self.frames = 0

    def update(self, features: Features, d: float) -> int:
        """Process one image's features ``S`` taken at distance ``d`` [m]; return matches.

        Notes
        -----
        Algorithm 4 removes a matched feature from ``S`` before the next landmark is
        paired. Here all landmarks are paired at once; when several claim the same
        feature, the one with the smallest descriptor distance keeps it (ties: the older
        landmark) and the others are treated as unmatched.
        """
        if d < self.distance_m - 1e-9:
            raise ValueError(
                f"d={d} is behind the last distance {self.distance_m}; the "
                "distance from the segment start never decreases"
            )
        self.distance_m = float(d)
        self.frames += 1
        n_s = len(features)
        T = self.tracked
        claimed = np.zeros(n_s, dtype=bool)
        matched_t = np.zeros(len(T), dtype=bool)
        if len(T) and n_s:
            idx1, dist1, idx2, dist2 = knn2(
                T.e, features.descriptors, binary=self.binary, device=self.device
            )
            ok = (idx2 >= 0) & (dist1 < np.float32(self.ratio) * dist2)
            rows = np.flatnonzero(ok)
            # resolve features claimed by several landmarks: best distance, then oldest
            order = rows[np.lexsort((rows, dist1[rows]))]
            for t in order:
                s = idx1[t]
                if not claimed[s]:
                    claimed[s] = True
                    matched_t[t] = True
                    T.k[t] += 1
                    T.v[t] = features.xy[s]
                    T.g[t] = d
        # unmatched tracks leave T for L (section 5.3.3)
        if len(T):
            self.mapped = self.mapped.concat(T.take(~matched_t))
            T = T.take(matched_t)
        fresh = ~claimed
        n_new = int(fresh.sum())
        new = _Tracks(
            features.descriptors[fresh],
            np.ones(n_new, np.int32),
            features.xy[fresh].astype(np.float32),
            features.xy[fresh].astype(np.float32),
            np.full(n_new, float(d)),
            np.full(n_new, float(d)),
        )
        self.tracked = T.concat(new)
        return int(matched_t.sum())

    def close(self, alpha: float, min_detections: int = 2) -> Segment:
        """End the segment: ``s = d``, ``L = L + T``; keep landmarks with ``k >= min``."""
        L = self.mapped.concat(self.tracked)
        keep = L.k >= min_detections
        L = L.take(keep)
        return Segment(alpha, self.distance_m, L.e, L.k, L.u, L.v, L.f, L.g)


@dataclass
class _Operator:
    mode: str = "stopped"  # "forward", "turn", "stopped"
    w: float = 0.0


@dataclass
class _SegmentStart:
    pose: Pose2D
    alpha: float
    distance_m: float = 0.0
    last: Pose2D | None = None


@dataclass
class TeachStatus:
    """What the live status line shows."""

    segments: int = 0
    mode: str = "stopped"
    distance_m: float = 0.0
    tracked: int = 0
    mapped: int = 0
    matches: int = 0
    extra: dict = field(default_factory=dict)


class Teacher:
    """Record a route while an operator drives turn-move (a Navigator that records).

    Parameters
    ----------
    extractor : FeatureExtractor, optional
        Feature scheme (STAR + BRIEF, 1000 features by default).
    config : TeachConfig, optional
    name : str
        Stored in the route.
    device : str, optional
        Warp device for binary matching; None uses OpenCV.
    clock : callable, optional
        Monotonic time source for timings.

    Notes
    -----
    Operator commands: :meth:`forward` starts (or continues) a segment, :meth:`turn`
    closes the current segment and turns in place, :meth:`stop` closes it and halts,
    :meth:`finish` closes it and returns the :class:`~exanav.maps.landmarks.Route`. After
    :meth:`turn` or :meth:`stop` the segment closes at the next :meth:`step`, whose frame
    and odometry (where the stop took effect) are its last; :meth:`finish` closes it at
    once. A segment's
    ``alpha`` is the odometric heading change between the end of the previous segment
    (or the start) and the moment forward motion begins.
    """

    def __init__(
        self,
        extractor: FeatureExtractor | None = None,
        config: TeachConfig | None = None,
        *,
        name: str = "",
        device: str | None = None,
        clock=time.perf_counter,
    ) -> None:
        self.extractor = extractor or create()
        self.config = config or TeachConfig()
        self.device = device
        self.clock = clock
        self.route = Route([], scheme=self.extractor.scheme, name=name)
        self._op = _Operator()
        self._reference: Pose2D | None = None  # heading reference for the next alpha
        #: Heading [rad] that the first segment's ``alpha`` is measured from; None: the
        #: heading at the first frame (a hybrid teach sets the path's, after an edge).
        self.entry_heading: float | None = None
        self._segment: _SegmentStart | None = None
        self._tracker: SegmentTracker | None = None
        self._last_pose: Pose2D | None = None
        self._closing = False  # stop/turn given: close the open segment at the next frame
        self._image_size: tuple[int, int] | None = None
        self.status = TeachStatus()

    # operator ---------------------------------------------------------------------
    def forward(self, w: float = 0.0) -> None:
        """Drive forward; a new segment starts at the next frame if none is open.

        ``w`` [rad/s] is the operator's small steering while driving a segment (0). A
        segment being closed (:meth:`stop` or :meth:`turn` before this frame) still
        closes; the new one starts at the same frame.
        """
        self._op = _Operator("forward", float(w))

    def turn(self, direction: float = 1.0, rate_rad_s: float | None = None) -> None:
        """Close the open segment and turn in place (``direction`` > 0: left/CCW).

        ``rate_rad_s`` overrides the configured turn rate (an operator slowing down).
        The segment closes at the next :meth:`step`, with that frame as its last.
        """
        self._closing = self._segment is not None
        rate = self.config.turn_rate_rad_s if rate_rad_s is None else abs(rate_rad_s)
        w = math.copysign(rate, direction)
        self._op = _Operator("turn", w)

    def stop(self) -> None:
        """Close the open segment and stop (at the next :meth:`step`, its last frame)."""
        self._closing = self._segment is not None
        self._op = _Operator("stopped", 0.0)

    def finish(self) -> Route:
        """Close the open segment now and return the taught route."""
        self.stop()
        self._close_segment()
        if self._image_size is not None:
            self.route.image_size = self._image_size
        return self.route

    @property
    def moving(self) -> bool:
        """True while a segment is open."""
        return self._segment is not None

    @property
    def segment_distance_m(self) -> float:
        """Distance travelled in the open segment [m] (0 when none is open)."""
        return self._segment.distance_m if self._segment else 0.0

    def _close_segment(self) -> None:
        if self._segment is None or self._tracker is None:
            return
        seg = self._tracker.close(self._segment.alpha, self.config.min_detections)
        self.route.segments.append(seg)
        _log.info(
            "segment %d closed: alpha %.3f rad, s %.2f m, %d landmarks",
            len(self.route.segments) - 1,
            seg.alpha,
            seg.s,
            len(seg),
        )
        self._reference = self._last_pose
        self._segment = None
        self._tracker = None
        self._closing = False

    # navigator --------------------------------------------------------------------
    def _record(
        self,
        frame: np.ndarray,
        odometry: Pose2D,
        feats: Features | None,
        timings: dict[str, float],
    ) -> tuple[int, Features]:
        """Advance the open segment's distance to ``odometry`` and track ``frame``.

        ``feats`` are the frame's features if already extracted (None: extract them).
        Returns the number of tracked landmarks matched and the features.
        """
        seg, tracker = self._segment, self._tracker
        assert seg is not None and seg.last is not None and tracker is not None
        seg.distance_m += math.hypot(odometry.x - seg.last.x, odometry.y - seg.last.y)
        seg.last = odometry
        t1 = self.clock()
        if feats is None:
            feats = self.extractor.extract(frame)
        t2 = self.clock()
        matches = tracker.update(feats, seg.distance_m)
        timings.update(features=1e3 * (t2 - t1), track=1e3 * (self.clock() - t2))
        return matches, feats

    def step(self, frame: np.ndarray, odometry: Pose2D) -> NavigatorOutput:
        """Record one frame (while moving forward) and return the operator's command."""
        t0 = self.clock()
        if self._reference is None:
            self._reference = (odometry if self.entry_heading is None
                               else Pose2D(odometry.x, odometry.y, self.entry_heading))
        self._image_size = (int(frame.shape[1]), int(frame.shape[0]))
        timings: dict[str, float] = {}
        matches = 0
        feats: Features | None = None
        if self._closing:
            # the stop took effect here: this frame is the closing segment's last
            matches, feats = self._record(frame, odometry, None, timings)
            self._last_pose = odometry
            self._close_segment()
        if self._op.mode == "forward":
            if self._segment is None:
                alpha = wrap_angle(odometry.theta - self._reference.theta)
                self._segment = _SegmentStart(odometry, alpha, 0.0, odometry)
                self._tracker = SegmentTracker(
                    self.extractor.descriptor_size,
                    self.extractor.binary,
                    self.config.ratio,
                    device=self.device,
                )
            matches, _ = self._record(frame, odometry, feats, timings)
            command = Command(self.config.forward_speed_m_s, self._op.w)
        elif self._op.mode == "turn":
            command = Command(0.0, self._op.w)
        else:
            command = Command.stop()
        self._last_pose = odometry
        tr = self._tracker
        self.status = TeachStatus(
            segments=len(self.route.segments) + (1 if self._segment else 0),
            mode=self._op.mode,
            distance_m=self.segment_distance_m,
            tracked=len(tr.tracked) if tr else 0,
            mapped=len(tr.mapped) if tr else 0,
            matches=matches,
        )
        timings["total"] = 1e3 * (self.clock() - t0)
        info = {
            "segment": self.status.segments - 1,
            "mode": self._op.mode,
            "distance_m": self.status.distance_m,
            "tracked": self.status.tracked,
            "mapped": self.status.mapped,
            "matches": matches,
        }
        return NavigatorOutput(command, "teaching", timings, info)
