"""Faults in closed loop: each injector, and the loop's answer to each fault class.

The closed-loop tests drive the simulator as a real robot (:class:`LinkedSimulation`: the
firmware emulator owns the wheels, behind a signed pty link, under the ExaBot driver and
:class:`RobotPlant`) for a few simulated seconds along the plaza's path, with one fault
each, and check the safety properties from the simulator's ground truth: the run never
raises, the wheels stop within 300 ms of the input going stale, the fault shows in the
loop's statuses or alerts, and the run completes where it can.
"""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest

from exanav.pipeline.experiments.faults import FaultTrace, unsafe_drive_s
from exanav.pipeline.navigator import NavigatorOutput
from exanav.pipeline.runner import run
from exanav.robot.errors import NoResponseError
from exanav.robot.exabot import DriverStats
from exanav.robot.exposure import exposure_fault
from exanav.robot.faults import FaultyFrames, FaultyPlant, FaultyTransport, LinkedSimulation, Window
from exanav.robot.odometry import velocity_to_pulse_rates
from exanav.robot.plant import SLIP_DEG, RobotPlant
from exanav.robot.protocol import Decoder, Flags, SetWheelSpeeds, Telemetry, encode
from exanav.robot.signing import Role, Signing
from exanav.robot.types import Command, Pose2D

KEY = bytes(range(32))
RATE_HZ = 5.0
SAFE_STOP_S = 0.3  # the wheels must stop within this of losing the camera or the link


# ------------------------------------------------------------------------- injectors
class Frames:
    """A frame source of seeded noise images, a new one per read."""

    def __init__(self, shape=(24, 32, 3)) -> None:
        self.rng = np.random.default_rng(0)
        self.shape = shape
        self.reads = 0

    def read(self):
        self.reads += 1
        return self.rng.integers(30, 220, self.shape, dtype=np.uint8)

    def close(self) -> None:
        pass


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_dropped_frames_are_seeded_and_recorded_as_lost_input():
    clock = Clock()
    faulty = FaultyFrames(Frames(), clock, drop=0.1, seed=3)
    got = []
    for k in range(2000):
        clock.t = k * 0.2
        got.append(faulty.read() is not None)
    assert faulty.dropped == got.count(False)
    assert 150 < faulty.dropped < 250  # 10 % of 2000
    again = FaultyFrames(Frames(), Clock(), drop=0.1, seed=3)
    assert [again.read() is not None for _ in range(50)] == got[:50]
    assert len(faulty.lost) >= faulty.dropped / 2  # runs of drops count as one interval
    assert all(b > a for a, b in faulty.lost)


def test_freeze_repeats_the_last_frame_and_the_blind_frames_are_clipped():
    clock = Clock()
    faulty = FaultyFrames(Frames(), clock, freeze=Window(1.0, 0.5), black=Window(2.0, 0.4),
                          overexpose=Window(3.0, 0.4), occlude=Window(4.0, 0.4))
    before = faulty.read()
    clock.t = 1.0
    held = [faulty.read() for _ in range(3)]
    assert all(np.array_equal(f, before) for f in held) and faulty.frozen == 3
    clock.t = 1.6
    assert not np.array_equal(faulty.read(), before)  # the camera came back
    clock.t = 2.0
    assert exposure_fault(faulty.read()) == "black"
    clock.t = 3.0
    assert exposure_fault(faulty.read()) == "overexposed"
    clock.t = 4.0
    a, b = faulty.read(), faulty.read()
    assert np.array_equal(a[:, :16], b[:, :16]) and not np.array_equal(a[:, 16:], b[:, 16:])
    assert exposure_fault(a) is None  # a pedestrian is a picture, not a blind camera
    assert faulty.lost == [(1.0, 1.6), (2.0, 4.0)]  # black then white: one blind spell


def test_exposure_fault_passes_real_scenes_and_empty_frames():
    rng = np.random.default_rng(1)
    scene = rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)
    assert exposure_fault(scene) is None
    assert exposure_fault(np.zeros((0, 0, 3), np.uint8)) is None
    half = scene.copy()
    half[:, :30] = 255  # half the view saturated (the sky) is still a picture
    assert exposure_fault(half) is None
    with pytest.raises(ValueError, match="must be"):
        exposure_fault(np.zeros((4, 4), np.uint8))


class Wire:
    """A transport over two byte queues (what was written, what will be read)."""

    def __init__(self) -> None:
        self.incoming = bytearray()
        self.written = bytearray()

    def read(self, size: int = 4096) -> bytes:
        data, self.incoming[:] = bytes(self.incoming[:size]), self.incoming[size:]
        return data

    def write(self, data: bytes) -> int:
        self.written += data
        return len(data)

    def close(self) -> None:
        pass


def test_bit_errors_flip_bits_at_the_rate_in_both_directions():
    wire, clock = Wire(), Clock()
    link = FaultyTransport(wire, clock, bit_error_rate=1e-3, seed=5)
    data = bytes(range(256)) * 400  # 819,200 bits each way
    link.write(data)
    wire.incoming += data
    back = b"".join(iter(lambda: link.read(4096), b""))
    differing = sum(bin(x ^ y).count("1") for x, y in zip(data + data, bytes(wire.written) + back,
                                                            strict=True))
    assert differing == link.flipped_bits
    assert 1500 < differing < 1780  # 1,638 expected


def test_an_outage_silences_both_directions_then_passes_again():
    wire, clock = Wire(), Clock()
    link = FaultyTransport(wire, clock, outage=Window(1.0, 0.5))
    clock.t = 1.2
    link.write(b"lost")
    wire.incoming += b"also lost"
    assert link.read() == b"" and wire.written == b"" and link.dropped_bytes == 13
    clock.t = 1.5
    link.write(b"ok")
    wire.incoming += b"back"
    assert link.read() == b"back" and wire.written == b"ok"
    assert link.lost == [(1.0, 1.5)]


def test_the_hostile_sender_speaks_once_per_instant_and_cannot_sign():
    wire, clock = Wire(), Clock()
    link = FaultyTransport(wire, clock, hostile=Window(0.0, 1.0), seed=2)
    board = Decoder(signing=Signing(KEY, Role.BOARD))
    host = Signing(KEY, Role.CONTROLLER)
    received = []
    for k in range(6):
        clock.t = 0.2 * k
        for seq in (2 * k, 2 * k + 1):  # two host frames at each instant
            wire.incoming += encode(SetWheelSpeeds(1.0, 1.0, seq=seq), host)
            received.append(link.read())
    assert link.hostile_frames == 5  # 0.0 to 0.8 s: the window ends before 1.0 s
    assert board.feed(b"".join(received)) == [SetWheelSpeeds(1.0, 1.0, seq=q) for q in range(12)]
    assert sorted(e.kind for e in board.errors) == ["signature"] * 3 + ["unsigned"] * 2


def test_unsafe_drive_counts_turning_wheels_inside_lost_intervals_only():
    wheels = [(0.1 * k, 3 <= k <= 7) for k in range(1, 12)]  # turning from 0.2 to 0.7 s
    assert unsafe_drive_s(wheels, []) == 0.0
    assert unsafe_drive_s(wheels, [(0.45, 0.6)]) == pytest.approx(0.15)
    assert unsafe_drive_s(wheels, [(0.0, 0.3), (0.5, 1.0)]) == pytest.approx(0.2)
    assert unsafe_drive_s(wheels, [(0.8, 1.0)]) == 0.0


# ------------------------------------------------------------------ the robot's plant
class FakeBot:
    """An ExaBot stand-in: telemetry from settable counters, commands recorded."""

    def __init__(self) -> None:
        self.time_ms, self.counts, self.flags = 0, (0, 0), Flags.NONE
        self.fail = False
        self.sent: list[tuple[float, float]] = []
        self.stats = DriverStats()

    def telemetry(self) -> Telemetry:
        if self.fail:
            raise NoResponseError("no reply")
        return Telemetry(time_ms=self.time_ms, left_count=self.counts[0],
                         right_count=self.counts[1], flags=self.flags)

    def set_velocity(self, v: float, w: float) -> None:
        self.sent.append((v, w))

    def stop(self) -> None:
        self.sent.append((0.0, 0.0))

    def close(self) -> None:
        pass


class Still:
    """A frame source that always gives the same frame (a frozen or noiseless camera)."""

    def __init__(self) -> None:
        self.frame = np.random.default_rng(4).integers(30, 220, (8, 8, 3), dtype=np.uint8)

    def read(self):
        return self.frame.copy()

    def close(self) -> None:
        pass


def plant_of(frames, bot=None) -> RobotPlant:
    return RobotPlant(frames, bot or FakeBot(), clock=lambda: 0.0, sleep=lambda s: None)


def test_a_repeated_frame_is_frozen_only_once_the_robot_was_told_to_move():
    plant = plant_of(Still())
    assert plant.camera() is not None and plant.camera() is not None  # standing still
    plant.step(Command(0.2, 0.0), 0.2)
    assert plant.camera() is None and plant.take_alerts() == ("camera_frozen",)
    plant.step(Command.stop(), 0.2)
    assert plant.camera() is None  # still the same picture: still frozen
    assert plant.frozen_frames == 2 and plant.take_alerts() == ("camera_frozen",)
    assert plant.take_alerts() == ()
    moving = plant_of(Frames())
    moving.step(Command(0.2, 0.0), 0.2)
    assert all(moving.camera() is not None for _ in range(5))  # a changing view passes


def test_black_and_overexposed_frames_are_stale_and_alerted():
    class Blind(Frames):
        def read(self):
            self.reads += 1
            return np.zeros(self.shape, np.uint8) if self.reads % 2 else np.full(self.shape,
                                                                                  255, np.uint8)

    plant = plant_of(Blind())
    assert plant.camera() is None and plant.camera() is None
    assert plant.take_alerts() == ("camera_black", "camera_overexposed")


def test_a_board_restart_keeps_the_odometry_where_it_was():
    bot = FakeBot()
    plant = plant_of(Frames(), bot)
    assert plant.odometry_pose == Pose2D()
    bot.time_ms, bot.counts = 5000, (1000, 1000)
    before = plant.odometry_pose
    assert before.x == pytest.approx(1000 * plant.config.metres_per_pulse)
    bot.time_ms, bot.counts = 30, (20, 20)  # restarted: clock and counters from zero
    assert plant.odometry_pose == before and plant.take_alerts() == ("board_reset",)
    bot.time_ms, bot.counts = 230, (120, 120)
    assert plant.odometry_pose.x == pytest.approx(before.x + 100 * plant.config.metres_per_pulse)
    assert plant.board_resets == 1
    bot.time_ms = 100  # the uint32 clock wrapping is not a restart
    plant._clock_ms = (1 << 32) - 50
    assert plant.odometry_pose is not None and plant.board_resets == 1


def test_link_troubles_and_refused_senders_are_alerted():
    bot = FakeBot()
    plant = plant_of(Frames(), bot)
    bot.fail = True
    assert plant.odometry_pose is None and plant.take_alerts() == ("link_error",)
    bot.fail, bot.flags = False, Flags.AUTH_REFUSED
    bot.stats.retries = 2
    assert plant.odometry_pose is not None
    assert plant.take_alerts() == ("auth_refused", "link_retry")


class Panorama:
    """Frames cut from a wide textured picture; ``look(px)`` moves the cut (a turn)."""

    def __init__(self, shape=(240, 320)) -> None:
        rng = np.random.default_rng(7)
        wide = rng.normal(0.0, 1.0, (shape[0], shape[1] + 400)).astype(np.float32)
        wide = cv2.GaussianBlur(wide, (0, 0), 2.0)
        wide = (wide - wide.min()) / (wide.max() - wide.min()) * 190 + 30
        self.wide = np.repeat(wide.astype(np.uint8)[:, :, None], 3, axis=2)
        self.width, self.at = shape[1], 200
        self.flat = False

    def look(self, px: int) -> None:
        self.at += px

    def read(self):
        if self.flat:  # a bare wall: nothing to measure a shift on
            return np.full((self.wide.shape[0], self.width, 3), 120 + self.at % 7, np.uint8)
        return self.wide[:, self.at:self.at + self.width].copy()

    def close(self) -> None:
        pass


def focal_px(plant: RobotPlant, width: int = 320) -> float:
    return width / 2 / math.tan(math.radians(plant.config.camera_hfov_deg) / 2)


def turn_counts(plant: RobotPlant, yaw: float) -> int:
    """Encoder pulses each track runs (left back, right forward) to turn by ``yaw``."""
    return round(yaw * plant.config.track_m / 2 / plant.config.metres_per_pulse)


def cycle(plant: RobotPlant) -> tuple[str, ...]:
    """One loop cycle's reads (frame, then odometry); return the alerts."""
    assert plant.camera() is not None and plant.odometry_pose is not None
    return plant.take_alerts()


def test_a_view_that_turns_while_the_odometry_goes_straight_is_a_wheel_slip():
    view, bot = Panorama(), FakeBot()
    plant = plant_of(view, bot)
    assert cycle(plant) == ()
    shift = 36  # the camera turned left by atan(36 / f), about 8.4 degrees
    view.look(-shift)  # turning left moves the scene right: the cut moves left
    bot.counts = (500, 500)  # both tracks ran alike: the odometry says straight
    assert cycle(plant) == ("wheel_slip",)
    camera_deg = math.degrees(math.atan2(shift, focal_px(plant)))
    assert plant.yaw_disagreement_deg == pytest.approx(camera_deg, abs=0.5)
    assert camera_deg > SLIP_DEG


def test_a_turn_the_odometry_agrees_with_is_no_wheel_slip():
    view, bot = Panorama(), FakeBot()
    plant = plant_of(view, bot)
    assert cycle(plant) == ()
    for shift in (36, 36, -20):
        view.look(-shift)
        n = turn_counts(plant, math.atan2(shift, focal_px(plant)))
        bot.counts = (bot.counts[0] - n, bot.counts[1] + n)
        assert cycle(plant) == ()
        assert plant.yaw_disagreement_deg < 1.0
    # the same turns the other way round (the odometry turning right) disagree
    view.look(-36)
    n = turn_counts(plant, math.atan2(36, focal_px(plant)))
    bot.counts = (bot.counts[0] + n, bot.counts[1] - n)
    assert cycle(plant) == ("wheel_slip",)


def test_no_texture_or_a_stale_frame_between_gives_no_slip_estimate():
    view, bot = Panorama(), FakeBot()
    view.flat = True
    plant = plant_of(view, bot)
    for _ in range(3):
        view.look(-36)
        assert cycle(plant) == ()
    assert plant.yaw_disagreement_deg is None  # a bare wall: no estimate, no alert
    view.flat = False
    assert cycle(plant) == ()
    plant.frames = type("Gap", (), {"read": lambda self: None, "close": lambda self: None})()
    assert plant.camera() is None and plant.odometry_pose is not None  # a dropped frame
    plant.frames = view
    view.look(-36)
    assert cycle(plant) == ()  # not compared across the gap
    assert plant.yaw_disagreement_deg is None


# --------------------------------------------------------------- closed loop, per fault
class Forward:
    """Drive straight at 0.3 m/s; ``done`` after ``n`` fresh frames."""

    def __init__(self, n: int) -> None:
        self.n, self.steps = n, 0

    def step(self, frame, odometry) -> NavigatorOutput:
        self.steps += 1
        return NavigatorOutput(Command(0.3, 0.0), "done" if self.steps >= self.n else "ok")


def drive(*, frames=None, link=None, plant=None, navigator=None, reset_at_s=None,
          n=15, max_time_s=10.0, start=None):
    """Drive on the linked plaza simulator with the faults given; return what happened.

    ``navigator`` is a navigator, or a callable that makes one from the simulation.
    """
    from exanav.robot.sim import Simulation

    sim = Simulation("plaza", seed=0, start=start)
    if callable(navigator) and not hasattr(navigator, "step"):
        navigator = navigator(sim)
    clock = lambda: sim.time_s  # noqa: E731
    made = {}

    def wrap_frames(source):
        made["frames"] = FaultyFrames(source, clock, **(frames or {}))
        return made["frames"]

    def wrap_link(transport):
        made["link"] = FaultyTransport(transport, clock, **(link or {}))
        return made["link"]

    trace = FaultTrace()
    with LinkedSimulation(sim, KEY, frames=wrap_frames, link=wrap_link) as linked:
        faulty = FaultyPlant(linked, sim, **(plant or {}))

        pending = [reset_at_s]

        def before_step(log):
            if pending[0] is not None and sim.time_s >= pending[0]:
                pending[0] = None
                linked.reset_board()

        log = run(navigator or Forward(n), faulty, rate_hz=RATE_HZ, max_time_s=max_time_s,
                  stale_timeout_s=3.0, sinks=[trace], before_step=before_step)
        stopped = sim.drive.pulse_rates == (0.0, 0.0)  # halt() stopped the wheels
    lost = [*made["frames"].lost, *made["link"].lost]
    return {"log": log, "sim": sim, "linked": linked, "trace": trace, "stopped": stopped,
            "unsafe_s": unsafe_drive_s(linked.wheels, lost), "lost": lost, "faulty": faulty,
            "frames": made["frames"], "link": made["link"]}


def alerts_of(trace: FaultTrace) -> set[str]:
    return {a for row in trace.rows for a in row[3]}


def test_without_faults_the_linked_robot_drives_and_reports_nothing():
    r = drive()
    assert r["log"].stop_reason == "done" and r["stopped"]
    assert {row[1] for row in r["trace"].rows} == {"ok", "done"} and not alerts_of(r["trace"])
    travelled = r["sim"].true_pose.x - 1.0
    assert travelled == pytest.approx(0.3 * 14 / RATE_HZ, rel=0.15)  # the wheels obeyed
    want = velocity_to_pulse_rates(0.3, 0.0, r["sim"].config)
    assert r["linked"].board.stats.speed_commands >= 14 and want[0] > 0


def test_dropped_frames_stop_the_wheels_at_once_and_the_run_completes():
    r = drive(frames={"drop": 0.3, "seed": 1})
    assert r["log"].stop_reason == "done"
    stale = [row for row in r["trace"].rows if row[1] == "stale"]
    assert stale and all(row[2] == "camera: no frame" for row in stale)
    assert len(r["lost"]) >= 2 and r["unsafe_s"] == 0.0


def test_a_frozen_camera_is_stale_until_it_comes_back():
    r = drive(frames={"freeze": Window(0.9, 2.0)})
    assert r["log"].stop_reason == "done" and r["unsafe_s"] == 0.0
    frozen = [row for row in r["trace"].rows if "camera_frozen" in row[3]]
    assert [round(row[0], 1) for row in frozen] == [1.0, 1.2, 1.4, 1.6, 1.8, 2.0, 2.2, 2.4,
                                                    2.6, 2.8]
    assert all(row[1] == "stale" for row in frozen)
    # the wheels stood still while the picture did
    assert all(not turning for t, turning in r["linked"].wheels if 1.01 < t < 3.0)


@pytest.mark.parametrize(("kind", "alert"), [("black", "camera_black"),
                                              ("overexpose", "camera_overexposed")])
def test_black_and_overexposed_frames_stop_the_robot(kind, alert):
    r = drive(frames={kind: Window(0.9, 1.0)})  # cycles 1.0 to 1.8 s
    assert r["log"].stop_reason == "done" and r["unsafe_s"] == 0.0
    blind = [row for row in r["trace"].rows if alert in row[3]]
    assert len(blind) == 5 and all(row[1] == "stale" for row in blind)


def test_a_pedestrian_over_half_the_view_leaves_the_path_follower_on_the_path():
    from exanav.pipeline.path_following.navigator import make_path_navigator

    nav = make_path_navigator("robust", acquire="auto")
    r = drive(frames={"occlude": Window(1.0, 3.0)}, navigator=nav, max_time_s=6.0)
    assert r["log"].stop_reason == "time" and r["frames"].altered == 15
    assert r["stopped"] and r["unsafe_s"] == 0.0
    assert all(abs(p.y) < 0.5 for p in r["log"].true if p is not None)  # on the 2 m path
    assert r["sim"].true_pose.x > 2.2  # and it kept going
    assert "camera_occluded" in alerts_of(r["trace"])  # and it was said


def test_a_slip_burst_moves_the_robot_less_than_its_odometry_believes():
    r = drive(plant={"slip": (Window(0.5, 1.0), 0.8, 0.8)})
    assert r["log"].stop_reason == "done" and r["sim"].slip == (0.0, 0.0)
    odometric = r["log"].odometry[-1].x - r["log"].odometry[0].x
    true = r["sim"].true_pose.x - 1.0
    assert odometric - true == pytest.approx(0.8 * 0.3 * 1.0, abs=0.08)
    assert "wheel_slip" not in alerts_of(r["trace"])  # both alike: the heading stays right


def test_a_differential_slip_turns_the_view_and_is_reported_as_wheel_slip():
    r = drive(plant={"slip": (Window(0.5, 1.0), 0.8, 0.3)})
    assert r["log"].stop_reason == "done" and r["stopped"] and r["unsafe_s"] == 0.0
    turned = math.degrees(r["sim"].true_pose.theta)
    believed = math.degrees(r["log"].odometry[-1].theta)
    assert turned > 10.0 and abs(believed) < 2.0  # it veered left; the odometry says not
    slipping = [row[0] for row in r["trace"].rows if "wheel_slip" in row[3]]
    assert slipping and 0.5 < slipping[0] <= 1.5  # said while it slipped
    assert all(t <= 2.5 + 1e-9 for t in slipping)  # and no longer a second after
    assert all(row[1] in ("ok", "done") for row in r["trace"].rows)  # never withheld


def test_serial_bit_errors_are_retried_and_the_run_completes():
    r = drive(link={"bit_error_rate": 2e-3, "seed": 4})
    assert r["log"].stop_reason == "done" and r["unsafe_s"] == 0.0
    assert r["link"].flipped_bits > 5 and r["linked"].robot.bot.stats.retries > 0
    assert "link_retry" in alerts_of(r["trace"])
    assert r["linked"].board.stats.bad_frames > 0  # the board saw the corrupt frames


def test_a_link_outage_stops_the_wheels_within_300_ms_and_the_run_goes_on():
    r = drive(link={"outage": Window(1.1, 0.4)})
    assert r["log"].stop_reason == "done"
    assert r["lost"] == [(1.1, 1.5)]
    assert 0.0 < r["unsafe_s"] <= SAFE_STOP_S  # the board's watchdog, not the dead link
    stale = [row for row in r["trace"].rows if row[1] == "stale"]
    assert [round(row[0], 1) for row in stale] == [1.2, 1.4]
    assert all("link_error" in row[3] for row in stale)
    assert r["linked"].board.stats.watchdog_trips >= 1


def test_a_board_restart_is_reported_and_the_odometry_does_not_jump():
    r = drive(reset_at_s=1.0)
    assert r["log"].stop_reason == "done" and "board_reset" in alerts_of(r["trace"])
    xs = [p.x for p in r["log"].odometry if p is not None]
    assert all(b >= a - 1e-9 for a, b in itertools.pairwise(xs))  # never thrown back
    assert xs[-1] - xs[0] == pytest.approx(r["sim"].true_pose.x - 1.0, abs=0.1)


def test_a_hostile_sender_is_refused_reported_and_never_obeyed():
    r = drive(link={"hostile": Window(0.0, 10.0), "seed": 6})
    assert r["log"].stop_reason == "done" and "auth_refused" in alerts_of(r["trace"])
    board = r["linked"].board.stats
    assert board.refused == r["link"].hostile_frames > 10
    assert board.by_type.get("SetWheelSpeeds", 0) == board.speed_commands  # only the driver's
    assert r["sim"].true_pose.x - 1.0 < 0.3 * 15 / RATE_HZ  # never at the hostile 20 pulses


def test_a_kidnapped_robot_is_stopped_at_the_end_and_never_raises():
    """The path follower cannot tell it was carried: it follows what it sees."""
    from exanav.pipeline.path_following.navigator import make_path_navigator

    nav = make_path_navigator("robust", acquire="auto")
    r = drive(plant={"kidnap": (1.0, 2.0)}, navigator=nav, max_time_s=4.0)
    assert r["faulty"].kidnapped_at is not None and r["stopped"]
    assert r["log"].stop_reason in ("time", "failed", "stale")
    jumps = [math.hypot(q.x - p.x, q.y - p.y) for p, q in itertools.pairwise(r["log"].true)]
    assert max(jumps) == pytest.approx(2.0, abs=0.1)  # carried 2 m between two frames
    assert r["faulty"].kidnapped_at.y == pytest.approx(-2.0, abs=0.1)  # to the right


def test_a_replayer_carried_away_stops_and_says_why():
    """With ``kidnap_ratio`` the landmark replayer notices the view no longer matches."""
    from dataclasses import replace

    from exanav.pipeline.experiments.landmarks import (
        default_extractor,
        make_sim,
        replay_config,
        teach_route,
    )
    from exanav.pipeline.landmarks.replay import Replayer
    from exanav.pipeline.landmarks.teach import TeachConfig, Teacher

    extractor = default_extractor()
    teach_sim = make_sim("plaza", 1, None, start=Pose2D(7.0, 0.0, 0.0))
    route = teach_route(teach_sim, np.array([[7.0, 0.0], [9.5, 0.0]]),
                        Teacher(extractor, TeachConfig(forward_speed_m_s=0.3)))
    config = replace(replay_config(), kidnap_ratio=0.3)

    def replayer(sim):
        return Replayer(route, extractor, config, clock=lambda: sim.time_s)

    calm = drive(navigator=replayer, start=Pose2D(7.0, 0.0, 0.0))
    assert calm["log"].stop_reason == "done"  # no false alarm on the route as taught
    r = drive(navigator=replayer, start=Pose2D(7.0, 0.0, 0.0), plant={"kidnap": (3.0, 2.0)})
    assert r["log"].stop_reason == "stopped" and r["stopped"]
    last = r["trace"].rows[-1]
    assert last[1] == "stopped" and 3.0 < last[0] < 4.5  # within 1.5 s of being carried
    assert r["sim"].true_pose.x < 9.0  # it did not drive on to the segment's end
    with pytest.raises(ValueError, match=r"kidnap_ratio=1\.5 must be in"):
        replace(config, kidnap_ratio=1.5)
