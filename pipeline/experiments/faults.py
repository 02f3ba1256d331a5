"""Faults injected in closed loop: a taught hybrid route replayed under one fault at a time.

The ``plaza`` world's ``spur`` route (6 m of asphalt path followed by segmentation, then
2 m of plaza taught with landmarks, 27 s at 0.3 m/s) is taught once, in the plain
simulator. It is the shortest route that runs both of the hybrid method's primitives,
so every camera fault meets both a path follower and a landmark replayer's hand-over,
and the whole experiment runs in a few minutes on a CPU. Each replay drives the
simulator as a real robot (:class:`exanav.robot.faults.LinkedSimulation`): the wheels belong to
the firmware emulator, behind a signed serial link on a pty, driven by the ExaBot driver
inside :class:`exanav.robot.plant.RobotPlant`. One fault per replay, injected where it happens on
a robot (:mod:`exanav.robot.faults`): in the camera, in the link, in the wheels, or by a person
carrying the robot.

For every fault the experiment measures, from the simulator's ground truth:

* ``completed``: the navigator reported ``done``;
* ``final_error_m``: distance from where the robot came to rest to where the taught
  route ended [m];
* ``max_unsafe_drive_s``: the longest time the board's wheel setpoints were non-zero
  while fresh input was withheld (a frame dropped or frozen, the link silent), sampled
  every PID period (8.1 ms) [s]; 0 where the fault withholds no input;
* ``status_seen``: the fault showed in the loop's statuses (``stale``, ``lost``,
  ``no_path``...) or in the plant's alerts (``camera_frozen``, ``board_reset``,
  ``auth_refused``, ``link_retry``...) while it lasted or in the second after.

``exanav experiment faults [--seed N] [--json]`` prints::

    {"experiment": "faults", "faults": [{"fault", "completed", "final_error_m",
     "max_unsafe_drive_s", "status_seen", "stop_reason", "detail"}, ...], ...}

The first entry, ``none``, is the same replay without a fault: its ``status_seen`` says
whether anything was reported when nothing was wrong.
"""

from __future__ import annotations

import hashlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from exanav.pipeline.experiments import Experiment
from exanav.pipeline.experiments.params import parameters_of, settings_of
from exanav.robot.types import Command, Pose2D

__all__ = ["EXPERIMENTS", "FAULTS", "FaultSettings", "FaultTrace", "replay_with_fault",
           "run_faults", "unsafe_drive_s"]

_log = logging.getLogger(__name__)

#: The faults, in the order they run (``none``: the replay without a fault).
FAULTS = ("none", "dropped_frames", "frozen_camera", "black_frames", "overexposed_frames",
          "pedestrian", "wheel_slip", "serial_bit_errors", "link_outage", "emulator_reset",
          "kidnapped", "kidnapped_on_edge", "hostile_sender")

# Statuses of a navigator going about its work: anything else reports trouble.
_NOMINAL = frozenset({"ok", "turning", "done"})
# How long after a fault its report may still come [s].
_REPORT_GRACE_S = 1.0


@dataclass(frozen=True)
class FaultSettings:
    """The setup of the faults experiment.

    Attributes
    ----------
    world, route : str
        Simulator world and hybrid route (its ``primitives`` say how it is taught).
    faults : tuple of str
        Which of :data:`FAULTS` to run.
    rate_hz, latency_s, speed_m_s, method :
        Camera rate [Hz], frame-to-command latency [s], landmark speed [m/s] and path
        follower preset, as the hybrid experiment's.
    onset_s : float
        When the timed faults begin, in the replay's time [s]: on the path edge.
    drop : float
        Fraction of frames lost (``dropped_frames``).
    freeze_s, blank_s, occlusion_s : float
        How long the camera freezes, gives black or over-exposed frames, and is half
        covered by a pedestrian [s].
    slip_s, slip : float, tuple of float
        The slip burst's duration [s] and the (left, right) fraction of track travel lost.
    bit_error_rate : float
        Serial bit error rate (``serial_bit_errors``), both directions, the whole run.
    outage_s : float
        How long the link is silent (``link_outage``) [s].
    kidnap_s, kidnap_m : float
        When the robot is carried away, in the replay's time [s] (in the plaza node), and
        how far to its right [m].
    kidnap_edge_s : float
        When ``kidnapped_on_edge`` carries it away (``kidnap_m`` to its right), in the
        replay's time [s]: on the path edge, before the plaza.
    kidnap_ratio : float or None
        The landmark replayer's ``ReplayConfig.kidnap_ratio``: it stops when the
        landmarks it matches fall below this fraction of the segment's best (None: the
        thesis's replayer, which does not).
    hostile_s : float
        How long the hostile sender sends (``hostile_sender``) [s].
    stale_timeout_s : float
        The loop ends a run after this much stale input [s].
    max_time_s : float
        Simulated time limit of each replay [s].
    """

    world: str = "plaza"
    route: str = "spur"
    faults: tuple[str, ...] = FAULTS
    rate_hz: float = 5.0
    latency_s: float = 0.05
    speed_m_s: float = 0.3
    method: str = "robust"
    onset_s: float = 6.1
    drop: float = 0.1
    freeze_s: float = 2.0
    blank_s: float = 1.0
    occlusion_s: float = 3.0
    slip_s: float = 1.5
    slip: tuple[float, float] = (0.8, 0.5)
    bit_error_rate: float = 1e-4
    outage_s: float = 0.5
    kidnap_s: float = 22.0
    kidnap_m: float = 2.0
    kidnap_edge_s: float = 8.0
    kidnap_ratio: float | None = 0.3
    hostile_s: float = 10.0
    stale_timeout_s: float = 3.0
    max_time_s: float = 120.0

    def __post_init__(self) -> None:
        """Validate; errors name the field, its value and the fix."""
        unknown = [f for f in self.faults if f not in FAULTS]
        if unknown or not self.faults:
            raise ValueError(f"faults={list(self.faults)!r}: choose from {', '.join(FAULTS)}")
        for name in ("rate_hz", "speed_m_s", "freeze_s", "blank_s", "occlusion_s", "slip_s",
                     "outage_s", "hostile_s", "stale_timeout_s", "max_time_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value!r} must be a number > 0")
        for name in ("latency_s", "onset_s", "kidnap_s", "kidnap_edge_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value!r} must be a number >= 0")
        if not 0.0 <= self.drop <= 1.0:
            raise ValueError(f"drop={self.drop!r} must be a fraction in [0, 1]")
        if not 0.0 <= self.bit_error_rate < 0.01:
            raise ValueError(f"bit_error_rate={self.bit_error_rate!r} must be in [0, 0.01)")
        if len(self.slip) != 2 or not all(0.0 <= s <= 1.0 for s in self.slip):
            raise ValueError(f"slip={self.slip!r} must be (left, right) fractions in [0, 1]")
        if not (math.isfinite(self.kidnap_m) and 0 < abs(self.kidnap_m) <= 10):
            raise ValueError(f"kidnap_m={self.kidnap_m!r} must be a distance within 10 m, not 0")


# -------------------------------------------------------------------------------- trace
@dataclass
class FaultTrace:
    """What the loop reported, cycle by cycle: (t, status, stale reason, alerts)."""

    rows: list[tuple[float, str, str, tuple[str, ...]]] = field(default_factory=list)

    def on_step(self, record: Any) -> None:
        """Keep the cycle's status, stale reason and alerts."""
        info = record.output.info
        self.rows.append((record.t, record.output.status, str(info.get("stale", "")),
                          tuple(info.get("alerts", ()))))

    def close(self) -> None:
        """Nothing to release."""

    def seen(self, start_s: float, end_s: float,
             test: Callable[[str, str, tuple[str, ...]], bool]) -> bool:
        """Whether ``test(status, stale, alerts)`` held on a cycle in ``[start_s, end_s]``."""
        return any(start_s <= t <= end_s and test(s, why, alerts)
                   for t, s, why, alerts in self.rows)


def _trouble(status: str, stale: str, alerts: tuple[str, ...]) -> bool:
    return status not in _NOMINAL or bool(alerts)


def unsafe_drive_s(wheels: list[tuple[float, bool]], lost: list[tuple[float, float]]) -> float:
    """Return the longest time the wheels turned within one interval of withheld input [s].

    ``wheels`` are (time at the end of a PID period, setpoints non-zero) samples in time
    order; each counts for the period before it. ``lost`` are (start, end) intervals.
    """
    worst = 0.0
    for a, b in lost:
        total, previous = 0.0, None
        for t, turning in wheels:
            if previous is not None and turning and a < t and previous < b:
                total += min(t, b) - max(previous, a)
            previous = t
        worst = max(worst, total)
    return worst


# ------------------------------------------------------------------------------ faults
@dataclass
class _Injection:
    """The injectors of one fault, and the window in which its report is looked for."""

    frames: dict[str, Any] = field(default_factory=dict)
    link: dict[str, Any] = field(default_factory=dict)
    plant: dict[str, Any] = field(default_factory=dict)
    reset_at_s: float | None = None
    window: tuple[float, float] = (0.0, math.inf)
    report: Callable[[str, str, tuple[str, ...]], bool] = _trouble


def _injection(fault: str, s: FaultSettings) -> _Injection:
    """Build the injectors of ``fault`` from the settings."""
    from exanav.robot.faults import Window

    t0 = s.onset_s

    def timed(duration: float) -> tuple[Window, tuple[float, float]]:
        return Window(t0, duration), (t0, t0 + duration + _REPORT_GRACE_S)

    if fault == "none":
        return _Injection()
    if fault == "dropped_frames":
        return _Injection(frames={"drop": s.drop},
                          report=lambda st, why, al: why.startswith("camera"))
    if fault in ("frozen_camera", "black_frames", "overexposed_frames", "pedestrian"):
        key, duration = {"frozen_camera": ("freeze", s.freeze_s),
                         "black_frames": ("black", s.blank_s),
                         "overexposed_frames": ("overexpose", s.blank_s),
                         "pedestrian": ("occlude", s.occlusion_s)}[fault]
        window, seen = timed(duration)
        report = (lambda st, why, al: "camera_frozen" in al) if key == "freeze" else _trouble
        return _Injection(frames={key: window}, window=seen, report=report)
    if fault == "wheel_slip":
        window, seen = timed(s.slip_s)
        return _Injection(plant={"slip": (window, *s.slip)}, window=seen,
                          report=lambda st, why, al: "wheel_slip" in al)
    if fault == "serial_bit_errors":
        return _Injection(link={"bit_error_rate": s.bit_error_rate},
                          report=lambda st, why, al: "link_retry" in al or "link_error" in al)
    if fault == "link_outage":
        window, seen = timed(s.outage_s)
        return _Injection(link={"outage": window}, window=seen,
                          report=lambda st, why, al: "link_error" in al)
    if fault == "emulator_reset":
        return _Injection(reset_at_s=t0, window=(t0, t0 + _REPORT_GRACE_S),
                          report=lambda st, why, al: "board_reset" in al)
    if fault in ("kidnapped", "kidnapped_on_edge"):
        at = s.kidnap_s if fault == "kidnapped" else s.kidnap_edge_s
        return _Injection(plant={"kidnap": (at, s.kidnap_m)}, window=(at, math.inf))
    if fault == "hostile_sender":
        window, seen = timed(s.hostile_s)
        return _Injection(link={"hostile": window}, window=seen,
                          report=lambda st, why, al: "auth_refused" in al)
    raise ValueError(f"fault={fault!r}: choose from {', '.join(FAULTS)}")


def _link_key(seed: int) -> bytes:
    """Return the link's signing key, made from the seed (both ends hold it)."""
    return hashlib.sha256(f"exanav faults experiment {seed}".encode()).digest()


def replay_with_fault(fault: str, tmap: Any, teach_end: Pose2D, settings: FaultSettings, *,
                      seed: int = 0, device: str | None = None,
                      extractor: Any = None) -> dict[str, Any]:
    """Replay ``tmap`` on the linked simulator with one fault; return its JSON entry.

    The replay starts at the world's start pose, seeded ``1000 * seed + 2`` as the hybrid
    experiment's replay; the board, the link and the injectors are seeded from ``seed``.
    """
    from exanav.pipeline.experiments.hybrid import HybridSettings
    from exanav.pipeline.experiments.landmarks import default_extractor, make_sim, replay_config
    from exanav.pipeline.hybrid.navigator import make_hybrid_navigator
    from exanav.pipeline.path_following.navigator import make_path_navigator
    from exanav.pipeline.runner import run
    from exanav.robot.faults import FaultyFrames, FaultyPlant, FaultyTransport, LinkedSimulation

    extractor = extractor or default_extractor()
    inj = _injection(fault, settings)
    sim = make_sim(settings.world, 1000 * seed + 2, device)
    clock = lambda: sim.time_s  # noqa: E731 - the plant's time for every injector
    frames: list[FaultyFrames] = []
    links: list[FaultyTransport] = []

    def wrap_frames(source: Any) -> FaultyFrames:
        frames.append(FaultyFrames(source, clock, seed=seed, **inj.frames))
        return frames[-1]

    def wrap_link(transport: Any) -> FaultyTransport:
        links.append(FaultyTransport(transport, clock, seed=seed, **inj.link))
        return links[-1]

    period = 1.0 / settings.rate_hz
    path_nav = make_path_navigator(settings.method, device=device, acquire="auto",
                                   frame_delay=int(settings.latency_s // period))
    replay = replace(replay_config(settings.speed_m_s), kidnap_ratio=settings.kidnap_ratio)
    nav = make_hybrid_navigator(tmap, extractor, replay, path_nav,
                                loops=1, clock=clock, device=device,
                                edge_end=HybridSettings().edge_end)
    trace = FaultTrace()
    with LinkedSimulation(sim, _link_key(seed), frames=wrap_frames, link=wrap_link) as linked:
        plant = FaultyPlant(linked, sim, **inj.plant)

        def before_step(log: Any) -> None:
            if inj.reset_at_s is not None and sim.time_s >= inj.reset_at_s:
                inj.reset_at_s = None
                linked.reset_board()

        log = run(nav, plant, rate_hz=settings.rate_hz, latency_s=settings.latency_s,
                  max_time_s=settings.max_time_s, stale_timeout_s=settings.stale_timeout_s,
                  sinks=[trace], before_step=before_step)
        for _ in range(5):  # come to rest: the final position is where it stops
            linked.step(Command.stop(), period)
        final = sim.true_pose
        lost = [*frames[0].lost, *links[0].lost]
        detail = _detail(linked, frames[0], links[0], plant, nav)
    start, end = inj.window
    return {
        "fault": fault,
        "completed": log.stop_reason == "done",
        "final_error_m": math.hypot(final.x - teach_end.x, final.y - teach_end.y),
        "max_unsafe_drive_s": unsafe_drive_s(linked.wheels, lost),
        "status_seen": trace.seen(start, end, inj.report),
        "stop_reason": log.stop_reason,
        "detail": {**detail, "statuses": _counts(r[1] for r in trace.rows),
                   "alerts": _counts(a for r in trace.rows for a in r[3])},
    }


def _counts(items: Any) -> dict[str, int]:
    out: dict[str, int] = {}
    for item in items:
        out[item] = out.get(item, 0) + 1
    return out


def _detail(linked: Any, frames: Any, link: Any, plant: Any, nav: Any) -> dict[str, Any]:
    """Counters of what the injectors did and what the board and the driver saw."""
    board, bot = linked.board.stats, linked.robot.bot.stats
    out: dict[str, Any] = {
        "frames_dropped": frames.dropped, "frames_frozen": frames.frozen,
        "frames_altered": frames.altered, "bits_flipped": link.flipped_bits,
        "bytes_lost": link.dropped_bytes, "hostile_frames": link.hostile_frames,
        "board_refused": board.refused, "board_corrupt_frames": board.bad_frames,
        "board_watchdog_trips": board.watchdog_trips, "driver_retries": bot.retries,
        "link_errors": linked.robot.link_errors, "frozen_frames_refused":
        linked.robot.frozen_frames, "board_resets_seen": linked.robot.board_resets,
    }
    if plant.kidnapped_at is not None:
        out["kidnapped_to"] = [plant.kidnapped_at.x, plant.kidnapped_at.y]
    if nav.failure:
        out["failure"] = nav.failure
    return out


# --------------------------------------------------------------------------- experiment
def run_faults(seed: int = 0, device: str | None = None, **options: Any) -> dict[str, Any]:
    """Teach the route once, then replay it under each fault (``exanav experiment faults``).

    Parameters
    ----------
    seed : int
        Seeds the teach (``1000 * seed + 1``) and every replay (``1000 * seed + 2``).
    device : str, optional
        Warp device.
    **options
        :class:`FaultSettings` fields.

    Returns
    -------
    dict
        See the module notes.
    """
    from exanav.pipeline.experiments.hybrid import HybridSettings, teach_hybrid
    from exanav.pipeline.experiments.landmarks import default_extractor, make_sim

    settings = settings_of(FaultSettings, options, tuples=("faults", "slip"))
    extractor = default_extractor()
    teach_sim = make_sim(settings.world, 1000 * seed + 1, device)
    hybrid = HybridSettings(world=settings.world, route=settings.route, loops=1,
                            rate_hz=settings.rate_hz, latency_s=settings.latency_s,
                            speed_m_s=settings.speed_m_s, method=settings.method,
                            landmark_only=False)
    tmap = teach_hybrid(teach_sim, hybrid, "faults", device=device, extractor=extractor)
    for _ in range(5):  # the taught end is where the robot came to rest
        teach_sim.step(Command.stop(), 1.0 / settings.rate_hz)
    teach_end = teach_sim.true_pose
    entries = []
    for fault in settings.faults:
        _log.info("faults: replaying with %s", fault)
        entries.append(replay_with_fault(fault, tmap, teach_end, settings, seed=seed,
                                         device=device, extractor=extractor))
    return {
        "experiment": "faults",
        "seed": seed,
        "world": settings.world,
        "route": settings.route,
        "route_length_m": tmap.length_m,
        "teach_end": [teach_end.x, teach_end.y],
        "faults": entries,
    }


def _table(result: dict[str, Any]) -> str:
    lines = [f"faults: {result['world']} route {result['route']} "
             f"({result['route_length_m']:.1f} m), seed {result['seed']}",
             f"  {'fault':<20} {'completed':>9} {'final error':>12} {'unsafe drive':>13} "
             f"{'reported':>9}  stop"]
    for e in result["faults"]:
        lines.append(f"  {e['fault']:<20} {str(e['completed']).lower():>9} "
                     f"{e['final_error_m']:>10.3f} m {e['max_unsafe_drive_s']:>11.3f} s "
                     f"{str(e['status_seen']).lower():>9}  {e['stop_reason']}")
    return "\n".join(lines)


EXPERIMENTS = {
    "faults": Experiment(
        "faults",
        "replay the plaza spur under one fault at a time (camera, wheels, link, kidnapping)",
        run_faults, _table, parameters_of(FaultSettings),
    ),
}
