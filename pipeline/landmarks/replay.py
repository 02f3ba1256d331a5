"""The autonomous navigation phase (thesis section 5.3.4, Algorithm 5).

At each segment start the robot turns by the segment's ``alpha`` using odometry and
resets its distance counter ``d``. Then, per frame: the landmarks with ``f <= d <= g``
are selected (strongest ``k`` first), their expected image positions are interpolated
linearly between ``u`` and ``v``, they are paired with the current features by the
heading estimator (:func:`exanav.pipeline.landmarks.matching.heading_votes`, the same votes as
``exanav eval-features`` scores; the thesis's one-way ratio test is
:data:`~exanav.pipeline.landmarks.matching.THESIS_VOTES`), and the horizontal differences
``p_x - u_x`` vote, weighted, into the histogram of section 5.3.5. The steering is
``w = c * mode``. The next segment starts when ``d >= s``.

Lost lock: when the histogram is flat or there are too few matches the replayer keeps
the odometric heading it had, slows down and reports ``lost``; after ``lost_timeout_s``
lost it stops (``stopped``). It never steers on a histogram that is not locked.

:class:`Replayer` implements the :class:`~exanav.pipeline.navigator.Navigator` protocol.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from exanav.maps.landmarks import Route, Segment
from exanav.pipeline.landmarks.features import FeatureExtractor, Features, create
from exanav.pipeline.landmarks.histogram import MODE_RADIUS_PX, HistogramVote, vote
from exanav.pipeline.landmarks.matching import PRODUCT_VOTES, VoteConfig, Votes, heading_votes
from exanav.pipeline.navigator import NavigatorOutput
from exanav.robot.odometry import wrap_angle
from exanav.robot.types import Command, Pose2D

__all__ = [
    "FrameCorrection",
    "ReplayConfig",
    "Replayer",
    "correct_heading",
    "estimate_distance",
    "predict",
]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReplayConfig:
    """Knobs of the replay phase.

    Attributes
    ----------
    gain_rad_s_per_px : float or None
        ``c`` of Algorithm 5 [rad/s per px]. None: ``heading_gain / focal_px`` with the
        focal length from ``hfov_rad`` and the map's image width, so that a mode of one
        pixel (``1 / focal_px`` rad of heading) gives ``heading_gain`` times that in rad/s.
    heading_gain : float
        Proportional gain on the heading error [1/s] used when ``gain_rad_s_per_px`` is
        None (1.0).
    hfov_rad : float
        Horizontal field of view of the camera [rad] (60 deg).
    speed_m_s : float
        Forward speed [m/s] (0.15, the ExaBot's cruising speed in the thesis).
    max_w_rad_s : float
        Steering saturation [rad/s] (0.6).
    turn_rate_rad_s : float
        Angular speed while turning by ``alpha`` [rad/s] (0.5).
    turn_tolerance_rad : float
        A turn is done when the odometric heading is this close (0.01 rad).
    votes : VoteConfig
        Which correspondences vote and with what weight: the heading estimator shared
        with ``exanav eval-features`` (default :data:`PRODUCT_VOTES`; the thesis's one-way
        ratio test 0.8 is :data:`~exanav.pipeline.landmarks.matching.THESIS_VOTES`).
    min_matches : float
        Fewest votes near the peak to steer (5).
    margin : float
        Peak must exceed the second peak by more than this many votes (2, section 6.10.3).
    min_confidence : float
        Peak must also exceed the second peak by this fraction of the peak
        (:attr:`HistogramVote.confidence`; 0 with the thesis's votes). With the
        candidates voting the second peak is the top of a floor of wrong candidates
        (hundreds of votes), whose noise alone exceeds ``margin``, and the floor is not
        flat (random pairs of columns differ by little more often than by much), so
        unrelated views reach confidences of 0.3 to 0.55. 0.3: the replays started off
        the route need it (the square 1 m right lost the route at 0.4, the corridor
        0.3 m right at 0.5); random images then lock 10 % of the time and unrelated
        scenes 27 % (thesis votes: 0 % and 20 %; docs/TEACH_REPLAY.md).
    lost_speed_m_s : float
        Speed while lost [m/s] (0.07).
    lost_timeout_s : float
        Stop after this long lost [s] (10).
    max_landmarks : int
        Pair at most this many map landmarks per frame, highest ``k`` first (500); the
        histogram mode is available whatever the number processed (section 5.3.5).
    correct : bool
        False turns the heading correction off (odometry-only replay, for comparison).
    visual_distance : bool
        An extension beyond Algorithm 5 (off by default): also correct the distance
        counter ``d`` from the rows of matched landmarks (see
        :func:`estimate_distance`), so that odometric scale error does not move the
        segment's end. The thesis counts ``d`` by odometry only.
    distance_gain : float
        Fraction of the visual-minus-odometric distance applied per frame (0.3).
    max_distance_step_m : float
        Largest distance correction per frame [m] (0.02).
    max_track_m : float
        Only landmarks tracked over at most this distance vote on ``d`` (1.5 m): linear
        interpolation of image rows is accurate over short tracks only.
    arrive : bool
        Reach the segment's end instead of passing it (True): when a frame period at the
        current speed would carry ``d`` past ``s``, the speed of that frame is cut to
        ``(s - d) / dt`` (``dt`` from ``clock``, the last frame period) and the segment
        ends at the next frame, wherever ``d`` then is (a robot that creeps or sticks at
        low speed cannot stall the replay). Without it the counter crosses ``s``
        anywhere within one frame's travel (6 cm at 0.3 m/s and 5 Hz), so each segment
        ends on average half a frame's travel long. This is the ``d >= s`` of Algorithm 5
        sampled at a finite frame rate, not an extra correction.
    kidnap_ratio : float or None
        An extension beyond Algorithm 5 (off by default): stop (``stopped``, with
        ``info["failure"]``) when the matches that agree with the mode
        (:attr:`FrameCorrection.inliers`) stay below this fraction of the most in a frame
        of the segment so far for ``kidnap_frames`` frames in a row. The view then no
        longer looks like the map's, as when the robot was carried away: a lock on the
        few landmarks left would bring it to the segment's end by distance alone,
        somewhere else. None: only a lock lost for ``lost_timeout_s``
        stops.
    kidnap_frames : int
        Frames in a row below ``kidnap_ratio`` that stop the replay (5).
    """

    gain_rad_s_per_px: float | None = None
    heading_gain: float = 1.0
    hfov_rad: float = math.radians(60.0)
    speed_m_s: float = 0.15
    max_w_rad_s: float = 0.6
    turn_rate_rad_s: float = 0.5
    turn_tolerance_rad: float = 0.01
    votes: VoteConfig = PRODUCT_VOTES
    min_matches: float = 5
    margin: float = 2
    min_confidence: float = 0.3
    lost_speed_m_s: float = 0.07
    lost_timeout_s: float = 10.0
    max_landmarks: int = 500
    correct: bool = True
    visual_distance: bool = False
    distance_gain: float = 0.3
    max_distance_step_m: float = 0.02
    max_track_m: float = 1.5
    arrive: bool = True
    kidnap_ratio: float | None = None
    kidnap_frames: int = 5

    def __post_init__(self) -> None:
        for name in (
            "heading_gain",
            "hfov_rad",
            "speed_m_s",
            "max_w_rad_s",
            "turn_rate_rad_s",
            "turn_tolerance_rad",
            "lost_timeout_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)} must be > 0")
        if self.gain_rad_s_per_px is not None and not self.gain_rad_s_per_px > 0:
            raise ValueError(f"gain_rad_s_per_px={self.gain_rad_s_per_px} must be > 0 or None")
        if not isinstance(self.votes, VoteConfig):
            raise ValueError(
                f"votes={self.votes!r} must be a VoteConfig (e.g. PRODUCT_VOTES or THESIS_VOTES)"
            )
        if not 0.0 <= self.min_confidence < 1.0:
            raise ValueError(f"min_confidence={self.min_confidence} must be in [0, 1)")
        if self.min_matches < 1 or self.margin < 0 or self.max_landmarks < 1:
            raise ValueError(
                f"min_matches={self.min_matches} (>= 1), margin={self.margin} (>= 0), "
                f"max_landmarks={self.max_landmarks} (>= 1) out of range"
            )
        if self.kidnap_ratio is not None and not 0.0 < self.kidnap_ratio < 1.0:
            raise ValueError(f"kidnap_ratio={self.kidnap_ratio} must be in (0, 1) or None")
        if self.kidnap_frames < 1:
            raise ValueError(f"kidnap_frames={self.kidnap_frames} must be >= 1")
        if not 0 <= self.lost_speed_m_s <= self.speed_m_s:
            raise ValueError(
                f"lost_speed_m_s={self.lost_speed_m_s} must be in [0, speed_m_s={self.speed_m_s}]"
            )

    def gain_for(self, image_width: int) -> float:
        """``c`` [rad/s per px] for images ``image_width`` pixels wide."""
        if self.gain_rad_s_per_px is not None:
            return self.gain_rad_s_per_px
        focal_px = 0.5 * image_width / math.tan(0.5 * self.hfov_rad)
        return self.heading_gain / focal_px


def predict(segment: Segment, d: float) -> tuple[np.ndarray, np.ndarray]:
    """Landmarks visible at distance ``d`` and their expected image positions.

    Parameters
    ----------
    segment : Segment
    d : float
        Distance from the segment start [m].

    Returns
    -------
    index : ndarray of shape (T,), int64
        Landmarks with ``f <= d <= g``, by decreasing ``k`` (ties: map order).
    p : ndarray of shape (T, 2), float32
        ``u + (d - f) / (g - f) * (v - u)`` (``u`` when ``g == f``) as (col, row) [px].
    """
    visible = np.flatnonzero((segment.f <= d) & (d <= segment.g))
    order = visible[np.lexsort((visible, -segment.k[visible]))]
    f, g = segment.f[order], segment.g[order]
    span = g - f
    t = np.divide(d - f, span, out=np.zeros_like(span), where=span > 0)
    u, v = segment.u[order].astype(np.float64), segment.v[order].astype(np.float64)
    p = u + t[:, None] * (v - u)
    return order, p.astype(np.float32)


@dataclass(frozen=True)
class FrameCorrection:
    """One frame's pairing and vote.

    Attributes
    ----------
    landmarks : ndarray of shape (T,), int64
        Map landmarks considered (visible at ``d``).
    predicted : ndarray of shape (T, 2), float32
        Their expected positions (col, row) [px].
    pairs : ndarray of shape (M, 2), int64
        (row into ``landmarks``, feature index) of the estimator's matches (the ratio
        test, mutual if the estimator says so): the correspondences drawn in figure 5.2
        and used by :func:`estimate_distance`. Empty when only candidates vote.
    differences : ndarray of shape (M,), float64
        ``p_x - u_x`` [px] per pair.
    histogram : HistogramVote
        The weighted vote of every correspondence in ``votes``.
    votes : Votes or None
        All votes (``a``: the rows of ``landmarks``, ``b``: the features).
    """

    landmarks: np.ndarray
    predicted: np.ndarray
    pairs: np.ndarray
    differences: np.ndarray
    histogram: HistogramVote
    votes: Votes | None = None

    @property
    def inliers(self) -> int:
        """Matches within the mode window (30 px) of the histogram's peak bin."""
        hist = self.histogram
        if hist.peak_bin < 0 or len(self.differences) == 0:
            return 0
        centre = hist.centres[hist.peak_bin]
        return int(np.count_nonzero(np.abs(self.differences - centre) < MODE_RADIUS_PX))


def correct_heading(
    segment: Segment,
    features: Features,
    d: float,
    *,
    votes: VoteConfig = PRODUCT_VOTES,
    max_landmarks: int = 500,
    device: str | None = None,
) -> FrameCorrection:
    """Pair the landmarks visible at ``d`` with ``features`` and vote (Algorithm 5 body).

    Parameters
    ----------
    segment : Segment
    features : Features
        The current frame's features.
    d : float
        Distance from the segment start [m].
    votes : VoteConfig
        The heading estimator (:func:`exanav.pipeline.landmarks.matching.heading_votes`), with
        the landmarks at their predicted positions as ``a`` and the features as ``b``.
    max_landmarks : int
        Pair at most this many landmarks, highest ``k`` first.
    device : str, optional
        Warp device for the two-neighbour search.

    Returns
    -------
    FrameCorrection
    """
    index, p = predict(segment, d)
    index, p = index[:max_landmarks], p[:max_landmarks]
    pairs = np.zeros((0, 2), np.int64)
    diffs = np.zeros(0)
    if not (len(index) and len(features)):
        return FrameCorrection(index, p, pairs, diffs, vote(diffs))
    cast = heading_votes(
        p,
        segment.descriptors[index],
        features.xy,
        features.descriptors,
        votes,
        binary=segment.binary,
        device=device,
    )
    m = cast.is_match
    pairs = np.stack([cast.idx_a[m], cast.idx_b[m]], axis=1)
    hist = vote(cast.dx, weights=cast.weight, refine=cast.is_match)
    return FrameCorrection(index, p, pairs, cast.dx[m], hist, cast)


def estimate_distance(
    segment: Segment,
    correction: FrameCorrection,
    features: Features,
    *,
    max_track_m: float = 1.5,
    min_row_motion_px: float = 4.0,
    min_votes: int = 5,
) -> tuple[float | None, int]:
    """Distance from the segment start implied by the rows of matched landmarks.

    For each correspondence in the histogram's mode window whose landmark moved at least
    ``min_row_motion_px`` rows over a track of at most ``max_track_m``, the observed row
    is placed on the landmark's track by inverting the interpolation of Algorithm 5:
    ``d_i = f + (row - u_row) / (v_row - u_row) * (g - f)``. Rows do not depend on the
    heading (the camera does not roll or pitch), so heading errors do not bias ``d_i``.

    Returns
    -------
    d : float or None
        Median of the ``d_i`` [m]; None with fewer than ``min_votes`` votes.
    votes : int
        Number of ``d_i``.
    """
    hist = correction.histogram
    if hist.peak_bin < 0 or len(correction.pairs) == 0:
        return None, 0
    inlier = np.abs(correction.differences - hist.centres[hist.peak_bin]) < MODE_RADIUS_PX
    pairs = correction.pairs[inlier]
    lm = correction.landmarks[pairs[:, 0]]
    observed = features.xy[pairs[:, 1], 1].astype(np.float64)
    ur, vr = segment.u[lm, 1].astype(np.float64), segment.v[lm, 1].astype(np.float64)
    f, g = segment.f[lm], segment.g[lm]
    span, rows = g - f, vr - ur
    ok = (span > 0) & (span <= max_track_m) & (np.abs(rows) >= min_row_motion_px)
    lam = np.divide(observed - ur, rows, out=np.full_like(rows, np.nan), where=ok)
    ok &= (lam > -0.5) & (lam < 1.5)
    if ok.sum() < min_votes:
        return None, int(ok.sum())
    return float(np.median(f[ok] + lam[ok] * span[ok])), int(ok.sum())


class Replayer:
    """Replay a taught route (a Navigator that steers by histogram voting).

    Parameters
    ----------
    route : Route
    extractor : FeatureExtractor, optional
        Must be the scheme the route was taught with (default: the route's scheme).
    config : ReplayConfig, optional
    device : str, optional
        Warp device for binary matching; None uses OpenCV.
    clock : callable, optional
        Monotonic time [s] for the lost timeout; the simulator passes its own clock so
        runs are deterministic.
    loops : int
        Traverse the route this many times (1). A closed route (the square of section
        5.5.3) starts each further loop by turning from the last segment's heading to
        the first one's: ``alpha_0 - sum(alpha)``.

    Notes
    -----
    Status values: ``turning`` (turning by ``alpha``), ``ok`` (steering on a locked
    histogram), ``lost`` (heading held by odometry, slow), ``stopped`` (lost for longer
    than ``lost_timeout_s``; the command is zero from then on) and ``done`` at the end of
    the last segment. ``stopped`` and ``done`` are final. Timings use
    :func:`time.perf_counter` whatever ``clock`` is.
    """

    def __init__(
        self,
        route: Route,
        extractor: FeatureExtractor | None = None,
        config: ReplayConfig | None = None,
        *,
        device: str | None = None,
        clock: Callable[[], float] = time.monotonic,
        loops: int = 1,
    ) -> None:
        if not route.segments:
            raise ValueError("route has no segments; teach one first (exanav teach)")
        if int(loops) != loops or loops < 1:
            raise ValueError(f"loops={loops} must be a positive integer")
        self.loops = int(loops)
        self.loop = 0
        alphas = [seg.alpha for seg in route.segments]
        self._loop_alpha = wrap_angle(alphas[0] - sum(alphas))
        self.route = route
        self.extractor = extractor or create(route.scheme)
        if self.extractor.scheme != route.scheme:
            raise ValueError(
                f"extractor scheme {self.extractor.scheme!r} differs from the map's "
                f"{route.scheme!r}; replay with the scheme the route was taught with"
            )
        self.config = config or ReplayConfig()
        self.device = device
        self.clock = clock
        self.gain = self.config.gain_for(route.image_size[0])
        self.segment_index = 0
        self.distance_m = 0.0
        self._phase = "turn"  # "turn", "move", "stopped", "done"
        self._turn_target: float | None = None
        self._last: Pose2D | None = None
        self._hold_theta = 0.0
        self._lost_since: float | None = None
        self._last_time: float | None = None  # clock at the previous frame
        self._arriving = False  # the last frame's speed was cut to reach s: end now
        self._best_matches = 0  # most landmarks matched in a frame of this segment
        self._few_matches = 0  # frames in a row below kidnap_ratio of that
        self.last_correction: FrameCorrection | None = None
        self.last_features: Features | None = None
        #: Heading [rad] that the first segment's turn starts from; None: the heading at
        #: the first frame (the hybrid navigator sets the path's, after an edge, as the
        #: teach measured that segment's ``alpha`` from it).
        self.entry_heading: float | None = None

    @property
    def segment(self) -> Segment:
        """The segment being traversed."""
        return self.route.segments[min(self.segment_index, len(self.route.segments) - 1)]

    def _start_turn(self, odometry: Pose2D) -> None:
        alpha = self.segment.alpha
        start = odometry.theta
        if self.loop > 0 and self.segment_index == 0:
            alpha = self._loop_alpha
        elif self.segment_index == 0 and self.entry_heading is not None:
            start = self.entry_heading
        self._turn_target = wrap_angle(start + alpha)
        self._phase = "turn"

    def step(self, frame: np.ndarray, odometry: Pose2D) -> NavigatorOutput:
        """Process one frame and return the steering command."""
        t0 = time.perf_counter()
        timings: dict[str, float] = {}
        info: dict = {"segment": self.segment_index, "loop": self.loop}
        if self._phase in ("done", "stopped"):
            return NavigatorOutput(Command.stop(), self._phase, {"total": 0.0}, info)
        now = self.clock()
        period = None if self._last_time is None else now - self._last_time
        self._last_time = now
        return self._step(frame, odometry, period, t0, timings, info)

    def _step(
        self,
        frame: np.ndarray,
        odometry: Pose2D,
        period: float | None,
        t0: float,
        timings: dict[str, float],
        info: dict,
    ) -> NavigatorOutput:
        """:meth:`step` after the clock is read; ``period`` is the last frame period [s]."""
        if self._turn_target is None and self._phase == "turn":
            self._start_turn(odometry)
        if self._phase == "turn":
            assert self._turn_target is not None
            err = wrap_angle(self._turn_target - odometry.theta)
            if abs(err) > self.config.turn_tolerance_rad:
                w = math.copysign(min(self.config.turn_rate_rad_s, max(2.0 * abs(err), 0.05)), err)
                info.update(turn_error_rad=err)
                timings["total"] = 1e3 * (time.perf_counter() - t0)
                return NavigatorOutput(Command(0.0, w), "turning", timings, info)
            self._phase = "move"
            self.distance_m = 0.0
            self._last = odometry
            self._hold_theta = self._turn_target
            self._lost_since = None
            self._arriving = False
            self._best_matches = self._few_matches = 0
        # moving along the segment
        assert self._last is not None
        self.distance_m += math.hypot(odometry.x - self._last.x, odometry.y - self._last.y)
        self._last = odometry
        if self.distance_m >= self.segment.s or self._arriving:
            self._arriving = False
            self.segment_index += 1
            if self.segment_index >= len(self.route.segments):
                if self.loop + 1 >= self.loops:
                    self._phase = "done"
                    _log.info("route done")
                    return NavigatorOutput(Command.stop(), "done", {"total": 0.0}, info)
                self.loop += 1
                self.segment_index = 0
                _log.info("loop %d done", self.loop)
            self._start_turn(odometry)
            info = {"segment": self.segment_index, "loop": self.loop}
            return self._step(frame, odometry, period, t0, timings, info)
        t1 = time.perf_counter()
        feats = self.extractor.extract(frame)
        t2 = time.perf_counter()
        corr = correct_heading(
            self.segment,
            feats,
            self.distance_m,
            votes=self.config.votes,
            max_landmarks=self.config.max_landmarks,
            device=self.device,
        )
        t3 = time.perf_counter()
        timings.update(features=1e3 * (t2 - t1), match=1e3 * (t3 - t2))
        self.last_correction, self.last_features = corr, feats
        hist = corr.histogram
        cfg = self.config
        locked = hist.locked(cfg.min_matches, cfg.margin, cfg.min_confidence)
        astray = self._astray(corr.inliers)
        if astray is not None:
            self._phase = "stopped"
            _log.warning("stopped: %s", astray)
            return NavigatorOutput(Command.stop(), "stopped", timings,
                                   {**info, "failure": astray})
        if cfg.visual_distance and locked:
            d_vis, votes = estimate_distance(self.segment, corr, feats, max_track_m=cfg.max_track_m)
            info.update(distance_votes=votes, visual_distance_m=d_vis)
            if d_vis is not None:
                step = cfg.distance_gain * (d_vis - self.distance_m)
                self.distance_m += float(
                    np.clip(step, -cfg.max_distance_step_m, cfg.max_distance_step_m)
                )
        if not cfg.correct:
            status, v = "ok", cfg.speed_m_s
            w = self._hold(odometry)
        elif locked:
            assert hist.mode is not None
            status, v = "ok", cfg.speed_m_s
            w = float(np.clip(self.gain * hist.mode, -cfg.max_w_rad_s, cfg.max_w_rad_s))
            self._hold_theta = odometry.theta
            self._lost_since = None
        else:
            now = self.clock()
            if self._lost_since is None:
                self._lost_since = now
                _log.info(
                    "lost lock at d=%.2f m in segment %d (%d votes, peak %d, second %d)",
                    self.distance_m,
                    self.segment_index,
                    hist.n,
                    hist.peak,
                    hist.second,
                )
            if now - self._lost_since > cfg.lost_timeout_s:
                self._phase = "stopped"
                _log.warning("stopped: lost for more than %.1f s", cfg.lost_timeout_s)
                return NavigatorOutput(Command.stop(), "stopped", timings, info)
            status, v = "lost", cfg.lost_speed_m_s
            w = self._hold(odometry)
        if cfg.arrive and period is not None and period > 0:
            # do not carry d past s in the coming frame period: reach s, end there
            reach = max(self.segment.s - self.distance_m, 0.0) / period
            if reach < v:
                v, self._arriving = reach, True
                info.update(arriving=True)
        info.update(
            distance_m=self.distance_m,
            segment_length_m=self.segment.s,
            landmarks=len(corr.landmarks),
            features=len(feats),
            matches=len(corr.differences),
            inliers=corr.inliers,
            histogram=hist.as_dict(),
            mode_px=hist.mode,
            confidence=hist.confidence,
            locked=locked,
        )
        timings["total"] = 1e3 * (time.perf_counter() - t0)
        return NavigatorOutput(Command(v, w), status, timings, info)

    def _astray(self, matches: int) -> str | None:
        """Return why the view no longer matches the map (``kidnap_ratio``), else None."""
        ratio = self.config.kidnap_ratio
        if ratio is None:
            return None
        self._best_matches = max(self._best_matches, matches)
        self._few_matches = self._few_matches + 1 if matches < ratio * self._best_matches else 0
        if self._few_matches < self.config.kidnap_frames:
            return None
        return (f"the view no longer matches the map: {matches} landmarks matched against "
                f"{self._best_matches} earlier in segment {self.segment_index}, for "
                f"{self._few_matches} frames (carried away, or the scene changed)")

    def _hold(self, odometry: Pose2D) -> float:
        """Steer back to the held odometric heading (no vision)."""
        err = wrap_angle(self._hold_theta - odometry.theta)
        return float(np.clip(2.0 * err, -self.config.max_w_rad_s, self.config.max_w_rad_s))
