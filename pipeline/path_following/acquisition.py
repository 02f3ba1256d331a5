"""Path acquisition: turn on the spot, find where a path lies ahead, then follow it.

The chapter-4 follower learns what the path looks like from its ROI, a patch of ground
just ahead of the robot (4.6.2). When the robot is placed at the side of the road
pointing away from it (4.9.2, figure 4.6), that patch shows the verge and the follower
models and follows the verge. The acquisition scan (:class:`Scan`, run by
:class:`~exanav.pipeline.path_following.navigator.PathNavigator` before it follows) turns on
the spot through a scan of headings measured by odometry (``scan_deg`` to the right of
the initial heading, then to the left), scores each view with :func:`band_score`,
turns back to the best heading and hands over to the follower; when no view shows a
band, the scan fails rather than drive on.

The cue is ground-plane geometry. Each view's path region is the follower's own mask
(the region its ROI model classifies as path); :class:`GroundCamera` back-projects the
mask's rows to metres on the ground with the known camera mounting. Facing along a
path, the region is a band bounded on both sides, of a plausible and roughly constant
ground width, seen along its length for metres; facing a lawn, it fills the image from
side to side; facing across a path, it is bounded in depth, not in width. Views are
compared with each other across the scan (argmax of a smoothed score), never with an
absolute threshold, and the scan spans only ``+-scan_deg`` of the initial heading, so
the robot keeps the direction of travel it was put down with (a path seen behind it
is another way along the same path).

Only what a real robot has is used: camera frames, the odometric heading and the
camera's mounting.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from exanav.robot.config import RobotConfig
from exanav.robot.types import Command

__all__ = ["OPTIONS", "SCAN_OPTIONS", "SCORE_OPTIONS", "GroundCamera", "Scan", "band_score",
           "best_heading"]

_log = logging.getLogger(__name__)

#: :func:`band_score`'s keyword options, which the scan passes on.
SCORE_OPTIONS = ("max_range_m", "min_width_m", "max_width_m", "width_ratio", "width_slope")
#: :class:`Scan`'s keyword options a user sets (``frame_delay`` follows from the runner's
#: latency instead).
SCAN_OPTIONS = ("scan_deg", "turn_rate_rad_s", "tolerance_deg", "window_deg")
#: Every acquisition option (``PathNavigator(acquisition=...)``).
OPTIONS = (*SCAN_OPTIONS, *SCORE_OPTIONS)


def _wrap(angle: float) -> float:
    """``angle`` wrapped to (-pi, pi] [rad]."""
    return math.atan2(math.sin(angle), math.cos(angle))


@dataclass(frozen=True)
class GroundCamera:
    """A level-mounted pinhole camera pitched down, seen as a map from rows to ground.

    Attributes
    ----------
    height_m : float
        Optical centre above the ground [m] (ExaBot: 0.40).
    tilt_deg : float
        Downward pitch of the optical axis [deg] (8).
    hfov_deg : float
        Horizontal field of view [deg] (66: the 3.5 mm lens on a 1/3" sensor).
    forward_m : float
        Optical centre ahead of the robot's rotation centre [m] (0.05).

    Notes
    -----
    Square pixels, principal point at the image centre, no distortion: the model of
    :class:`exanav.robot.sim.CameraConfig` with ``k1 = k2 = 0``. Without roll, every image row
    sees a ground line at one distance ahead, so :meth:`rows` gives per-row distances
    and per-column lateral scales. The defaults are the ExaBot's
    (:class:`exanav.robot.config.RobotConfig`); :meth:`from_robot` reads any robot profile.
    """

    height_m: float = 0.40
    tilt_deg: float = 8.0
    hfov_deg: float = 66.0
    forward_m: float = 0.05

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        if not self.height_m > 0:
            raise ValueError(f"height_m={self.height_m} must be > 0 (camera above the ground)")
        if not 0.0 < self.tilt_deg < 80.0:
            raise ValueError(
                f"tilt_deg={self.tilt_deg} must be in (0, 80) degrees down: a camera that "
                f"does not look down sees no ground rows to measure"
            )
        if not 1.0 <= self.hfov_deg <= 170.0:
            raise ValueError(f"hfov_deg={self.hfov_deg} must be in [1, 170] degrees")

    @classmethod
    def from_robot(cls, robot: RobotConfig) -> GroundCamera:
        """Return the camera mounting of a robot profile (its ``camera_*`` fields)."""
        return cls(height_m=robot.camera_height_m, tilt_deg=robot.camera_tilt_deg,
                   hfov_deg=robot.camera_hfov_deg, forward_m=robot.camera_forward_m)

    def band_rows(self, width: int, height: int, near_m: float, far_m: float) -> tuple[int, int]:
        """Image rows whose whole ground strip lies between two distances ahead.

        Parameters
        ----------
        width, height : int
            Frame size [px].
        near_m, far_m : float
            Ground distances ahead of the robot's centre [m], ``0 <= near_m < far_m``.

        Returns
        -------
        (int, int)
            ``(top, bottom)``: rows ``top <= row < bottom`` see the ground from
            ``near_m`` to ``far_m`` ahead (each row's near and far edges inside them).

        Raises
        ------
        ValueError
            If no whole row of a ``width`` x ``height`` frame lies between the two
            distances (the band is above the horizon, below the bottom row, or thinner
            than a row): the message gives the ground the frame sees.

        Notes
        -----
        The ExaBot's camera at 320x240 with 1.25-1.85 m gives rows 140-164
        (``(140, 165)``); at 160x120 ``(70, 82)``, at 640x480 ``(280, 330)``.
        """
        if not 0 <= near_m < far_m:
            raise ValueError(f"near_m={near_m}, far_m={far_m}: need 0 <= near_m < far_m [m]")
        edges, _ = self.rows(width, height)
        # edges[r] is row r's far edge and edges[r + 1] its near edge (rows go nearer
        # downwards); a small tolerance keeps a band whose limit is a row edge stable
        # against rounding.
        inside = (edges[:-1] <= far_m + 1e-9) & (edges[1:] >= near_m - 1e-9)
        rows = np.flatnonzero(inside)
        if rows.size == 0:
            seen = edges[np.isfinite(edges)]
            far_seen = f"{seen.max():.2f}" if seen.size else "no ground"
            raise ValueError(
                f"near_m={near_m}, far_m={far_m}: no whole image row of a {width}x{height} "
                f"frame sees the ground between them (it sees {edges[-1]:.2f} to {far_seen} m "
                f"ahead); choose look-ahead distances inside that range, at least a row apart"
            )
        return int(rows[0]), int(rows[-1]) + 1

    def rows(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Ground geometry of a ``width`` x ``height`` frame's rows.

        Returns
        -------
        edges_m : ndarray of shape (height + 1,), float64
            Distance ahead of the robot's centre [m] seen by each row's top edge
            (``edges_m[r]``) and bottom edge (``edges_m[r + 1]``); ``inf`` at and above
            the horizon.
        lateral_m : ndarray of shape (height, width), float64
            Ground distance to the left of the robot's axis [m] seen by each pixel's
            centre; NaN at and above the horizon.
        """
        if width < 1 or height < 1:
            raise ValueError(f"frame size {width}x{height} must be at least 1x1 px")
        f = 0.5 * width / math.tan(math.radians(self.hfov_deg) / 2.0)
        a = math.radians(self.tilt_deg)
        # Camera ray (xn, yn, 1) in robot axes: (cos a - yn sin a, -xn, -(sin a + yn cos a)).
        yn_edges = (np.arange(height + 1, dtype=np.float64) - height / 2.0) / f
        down = math.sin(a) + yn_edges * math.cos(a)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(down > 1e-9, self.height_m / down, np.inf)
            edges = np.where(
                np.isfinite(t), self.forward_m + t * (math.cos(a) - yn_edges * math.sin(a)),
                np.inf,
            )
        yn = (np.arange(height, dtype=np.float64) + 0.5 - height / 2.0) / f
        xn = (np.arange(width, dtype=np.float64) + 0.5 - width / 2.0) / f
        down_c = math.sin(a) + yn * math.cos(a)
        t_c = np.where(down_c > 1e-9, self.height_m / np.maximum(down_c, 1e-9), np.nan)
        lateral = -t_c[:, None] * xn[None, :]
        return edges, lateral


def band_score(
    mask: np.ndarray,
    camera: GroundCamera | None = None,
    *,
    max_range_m: float = 12.0,
    min_width_m: float = 0.5,
    max_width_m: float = 4.0,
    width_ratio: float = 1.5,
    width_slope: float | None = 0.2,
) -> float:
    """Metres of ground ahead over which a view's path region is a band seen lengthwise.

    A row of the mask counts when its region is bounded on both sides inside the image
    (neither its first nor its last path pixel is on the image border) and spans
    ``min_width_m`` to ``max_width_m`` on the ground, within ``width_ratio`` of the
    median width of such rows. The score is the ground depth [m] those rows see, up to
    ``max_range_m`` ahead, then

    * times ``exp(-|slope| / width_slope)``, where ``slope`` is the least-squares change
      of the counted rows' ground width per metre ahead: a path keeps its width, the
      wedge of lawn between a path and a shadow or a wall does not;
    * minus the depth of the rows where the region fills the image from side to side
      although the image sees more ground there than the band's median width: a region
      wider than the band is a lawn, whatever bounds it further away (floored at 0).

    Parameters
    ----------
    mask : ndarray of shape (H, W)
        Path region of one view (non-zero = path), e.g. :attr:`PathResult.mask`.
    camera : GroundCamera, optional
        The camera's mounting (default: the ExaBot's).
    max_range_m : float
        Rows seeing the ground beyond this distance ahead do not count [m] (> 0).
    min_width_m, max_width_m : float
        Plausible ground width of a path [m], ``0 <= min < max``.
    width_ratio : float
        Rows wider or narrower than the median counted width by more than this factor
        do not count (>= 1).
    width_slope : float or None
        Scale of the width-change penalty [m of width per m ahead] (> 0); None: off.

    Returns
    -------
    float
        >= 0 [m]; 0 for a region that fills the image's width, an empty mask, or a
        region seen only across.

    Notes
    -----
    A score is meant to be compared with the scores of other views from the same
    place (:func:`best_heading`), not with a fixed threshold: how far a band is seen
    depends on the path's bends and what stands beside it.
    """
    m = np.asarray(mask)
    if m.ndim != 2 or min(m.shape) < 2:
        raise ValueError(f"mask has shape {m.shape}; pass an (H, W) path mask, H, W >= 2")
    _check_band_options(max_range_m, min_width_m, max_width_m, width_ratio, width_slope)
    camera = camera or GroundCamera()
    h, w = m.shape
    edges, lateral = camera.rows(w, h)
    on = m != 0
    rows = np.flatnonzero(on.any(axis=1) & (edges[1:] <= max_range_m))
    if rows.size == 0:
        return 0.0
    first = on[rows].argmax(axis=1)
    last = w - 1 - on[rows, ::-1].argmax(axis=1)
    width_m = np.abs(lateral[rows, first] - lateral[rows, last])
    bounded = (first > 0) & (last < w - 1) & (width_m >= min_width_m) & (width_m <= max_width_m)
    if not bounded.any():
        return 0.0
    median = float(np.median(width_m[bounded]))
    bounded &= (width_m <= width_ratio * median) & (width_m * width_ratio >= median)
    near, far = edges[rows + 1], np.minimum(edges[rows], max_range_m)
    depth = far - near
    score = float(np.sum(depth[bounded]))
    if width_slope is not None and bounded.sum() >= 2:
        score *= _width_change_factor(near[bounded], width_m[bounded], depth[bounded],
                                      width_slope)  # fmt: skip
    footprint = np.abs(lateral[rows, 0] - lateral[rows, w - 1])
    lawn = (first == 0) & (last == w - 1) & (footprint > median)
    return max(score - float(np.sum(depth[lawn])), 0.0)


def _check_band_options(
    max_range_m: float, min_width_m: float, max_width_m: float, width_ratio: float,
    width_slope: float | None,
) -> None:
    """Validate :func:`band_score`'s options; errors name the option, its value and the rule."""
    if not max_range_m > 0:
        raise ValueError(f"max_range_m={max_range_m} must be > 0")
    if not 0 <= min_width_m < max_width_m:
        raise ValueError(
            f"min_width_m={min_width_m}, max_width_m={max_width_m}: need 0 <= min < max"
        )
    if not width_ratio >= 1:
        raise ValueError(f"width_ratio={width_ratio} must be >= 1")
    if width_slope is not None and not width_slope > 0:
        raise ValueError(f"width_slope={width_slope} must be > 0 (None: no penalty)")


def _width_change_factor(
    near_m: np.ndarray, width_m: np.ndarray, depth_m: np.ndarray, width_slope: float
) -> float:
    """Return ``exp(-|slope| / width_slope)``, 1 when the rows all lie at one distance.

    ``slope`` is the depth-weighted least-squares change of the rows' ground width per
    metre ahead.
    """
    dx = near_m - np.average(near_m, weights=depth_m)
    var = float(np.average(dx * dx, weights=depth_m))
    if not var > 0:
        return 1.0
    slope = float(np.average(dx * (width_m - np.average(width_m, weights=depth_m)),
                             weights=depth_m)) / var  # fmt: skip
    return math.exp(-abs(slope) / width_slope)


def best_heading(
    headings_rad: np.ndarray, scores: np.ndarray, window_rad: float = math.radians(30.0)
) -> tuple[float, float]:
    """Choose the heading of a scan whose neighbourhood scores best.

    Each view's score is averaged with those of the views within ``window_rad / 2`` of
    its heading (the centre of a plateau of good views wins over its flank); the
    highest average wins, ties to the heading nearest 0 (the least turning).

    Parameters
    ----------
    headings_rad : ndarray of shape (N,)
        Headings of the views relative to the scan's start [rad], unwrapped.
    scores : ndarray of shape (N,)
        The views' :func:`band_score`.
    window_rad : float
        Width of the averaging window [rad] (>= 0).

    Returns
    -------
    (float, float)
        The chosen heading [rad] and its averaged score.
    """
    h = np.asarray(headings_rad, np.float64).reshape(-1)
    s = np.asarray(scores, np.float64).reshape(-1)
    if h.size == 0 or h.shape != s.shape:
        raise ValueError(
            f"headings_rad {h.shape} and scores {s.shape} must be non-empty and alike"
        )
    if not window_rad >= 0:
        raise ValueError(f"window_rad={window_rad} must be >= 0")
    near = np.abs(h[:, None] - h[None, :]) <= window_rad / 2.0 + 1e-12
    smooth = (near * s[None, :]).sum(axis=1) / near.sum(axis=1)
    best = smooth.max()
    ties = np.flatnonzero(smooth >= best - 1e-12)
    k = int(ties[np.argmin(np.abs(h[ties]))])
    return float(h[k]), float(smooth[k])




class Scan:
    """The acquisition scan's state machine: odometric headings and view scores in, turns out.

    Phases (:attr:`phase`):

    ``scan_right``
        Turn right at ``turn_rate_rad_s`` until ``scan_deg`` right of the heading the
        scan began at; every frame is a scored view (:meth:`view`).
    ``scan_left``
        Turn left until ``scan_deg`` left of it; every frame is a scored view.
    ``return``
        Turn to the heading :func:`best_heading` chose, proportionally, until within
        ``tolerance_deg`` of it; then ``done``.
    ``done``
        Hand over to the follower (:meth:`turn` returns None).
    ``failed``
        No view scored above 0: there is no path band to turn to (:attr:`failure`).

    The scan spans only ``+-scan_deg`` of the heading it began at: a path seen behind the
    robot is the same path the other way, so the way the robot was put down gives the
    direction of travel (figure 4.6).

    Parameters
    ----------
    scan_deg : float
        Half-width of the scan around the initial heading [deg], in (0, 180].
    turn_rate_rad_s : float
        Turn rate of the scan [rad/s] (> 0); at 4 Hz, 0.8 rad/s scores a view every
        11.5 degrees.
    tolerance_deg : float
        The return ends within this of the chosen heading [deg] (> 0).
    window_deg : float
        Averaging window of :func:`best_heading` [deg] (>= 0).
    frame_delay : int
        Frames by which each frame is older than the odometry that comes with it (the
        runner's latency in whole frames, >= 0): a view is scored at the heading it was
        taken.
    """

    def __init__(
        self,
        *,
        scan_deg: float = 90.0,
        turn_rate_rad_s: float = 0.8,
        tolerance_deg: float = 3.0,
        window_deg: float = 30.0,
        frame_delay: int = 0,
    ) -> None:
        if not 0 < scan_deg <= 180:
            raise ValueError(f"scan_deg={scan_deg} must be in (0, 180] degrees")
        if not turn_rate_rad_s > 0:
            raise ValueError(f"turn_rate_rad_s={turn_rate_rad_s} must be > 0")
        if not tolerance_deg > 0:
            raise ValueError(f"tolerance_deg={tolerance_deg} must be > 0")
        if not window_deg >= 0:
            raise ValueError(f"window_deg={window_deg} must be >= 0")
        if isinstance(frame_delay, bool) or int(frame_delay) != frame_delay or frame_delay < 0:
            raise ValueError(f"frame_delay={frame_delay!r} must be an integer >= 0 (frames)")
        self.scan_rad = math.radians(scan_deg)
        self.turn_rate = float(turn_rate_rad_s)
        self.tolerance = math.radians(tolerance_deg)
        self.window = math.radians(window_deg)
        self.frame_delay = int(frame_delay)
        self.begin(0.0)

    def begin(self, theta: float) -> None:
        """Start a scan at the odometric heading ``theta`` [rad]: forget any earlier one."""
        self.phase = "scan_right"
        self.headings: list[float] = []
        self.scores: list[float] = []
        self.target_rad = 0.0
        self.target_score = 0.0
        self.failure = ""
        self._heading = 0.0
        self._last_theta = float(theta)
        self._recent: deque[float] = deque(maxlen=self.frame_delay + 1)

    @property
    def scanning(self) -> bool:
        """True while frames are scored (``scan_right`` and ``scan_left``)."""
        return self.phase in ("scan_right", "scan_left")

    def track(self, theta: float) -> float:
        """Unwrapped heading [rad] relative to where the scan began, from odometry ``theta``."""
        self._heading += _wrap(float(theta) - self._last_theta)
        self._last_theta = float(theta)
        return self._heading

    def view(self, heading: float, score: float) -> None:
        """Record a scored view taken with the robot at ``heading`` [rad] (from :meth:`track`).

        The view's heading is the one ``frame_delay`` frames ago, where its frame was
        taken. Ends ``scan_right`` past ``-scan_deg`` and ``scan_left`` past ``scan_deg``,
        then chooses the heading to return to (or fails: no view scored above 0).
        """
        if not self.scanning:
            raise ValueError(f"view() in phase {self.phase!r}; views are scored while scanning")
        if not (math.isfinite(score) and score >= 0):
            raise ValueError(f"score={score} must be a finite band_score >= 0 [m]")
        self._recent.append(heading)
        self.headings.append(self._recent[0])
        self.scores.append(float(score))
        if self.phase == "scan_right" and heading <= -self.scan_rad:
            self.phase = "scan_left"
        if self.phase == "scan_left" and heading >= self.scan_rad:
            self._choose()

    def turn(self, heading: float) -> Command | None:
        """Return the turn on the spot for this frame, or None once the scan has handed over.

        Raises
        ------
        ValueError
            In phase ``failed``: there is nothing to turn to (:attr:`failure`).
        """
        if self.phase == "failed":
            raise ValueError(f"the scan failed ({self.failure}); there is no heading to turn to")
        if self.phase == "scan_right":
            return Command(0.0, -self.turn_rate)
        if self.phase == "scan_left":
            return Command(0.0, self.turn_rate)
        if self.phase == "return":
            err = self.target_rad - heading
            if abs(err) > self.tolerance:
                return Command(0.0, math.copysign(min(self.turn_rate, max(0.15, 2.0 * abs(err))),
                                                  err))
            self.phase = "done"
            _log.info("acquisition: following from %.1f deg (score %.2f)",
                      math.degrees(heading), self.target_score)
        return None

    def _choose(self) -> None:
        """End the scan: choose the heading to return to, or fail."""
        target, score = best_heading(np.array(self.headings), np.array(self.scores),
                                     self.window)
        if score <= 0:
            self.phase = "failed"
            self.failure = (
                f"no view of the scan ({len(self.scores)} views, "
                f"+-{math.degrees(self.scan_rad):.0f} deg) shows a path band"
            )
            _log.warning("acquisition: %s", self.failure)
            return
        self.target_rad, self.target_score = target, score
        self.phase = "return"
        _log.info("acquisition: %d views, best %.1f deg (score %.2f)", len(self.scores),
                  math.degrees(target), score)
