"""The firmware emulator on its injected clock (no I/O, no real time)."""

from __future__ import annotations

import pytest

from exanav.robot.config import RobotConfig
from exanav.robot.firmware import FirmwareEmulator, SensorReadings
from exanav.robot.protocol import (
    Ack,
    ClearEmergencyStop,
    Decoder,
    EmergencyStop,
    Flags,
    Heartbeat,
    Nack,
    NackReason,
    SetPidGains,
    SetWheelSpeeds,
    Stop,
    Telemetry,
    TelemetryRequest,
    encode,
)

CFG = RobotConfig()


def send(fw: FirmwareEmulator, message):
    """Encode, deliver and decode the replies (the full byte path)."""
    decoder = Decoder()
    out = []
    for frame in fw.receive(encode(message)):
        out += decoder.feed(frame)
    assert not decoder.errors
    return out


def test_speed_command_reaches_the_wheels():
    fw = FirmwareEmulator()
    assert send(fw, SetWheelSpeeds(10, -6, seq=1)) == [Ack(0x01, seq=1)]
    for _ in range(20):  # keep feeding the watchdog while time passes
        fw.advance(0.05)
        send(fw, Heartbeat())
    left, right = fw.drive.measured_pulse_rates
    assert abs(left - 10) <= 1 and abs(right + 6) <= 1
    (tel,) = send(fw, TelemetryRequest(seq=2))
    assert isinstance(tel, Telemetry) and tel.seq == 2
    assert tel.left_count > 0 > tel.right_count
    assert tel.flags == Flags.NONE and tel.time_ms == 1000


def test_watchdog_stops_motors_within_300_ms_of_the_last_command():
    fw = FirmwareEmulator()
    fw.advance(0.1)
    send(fw, Heartbeat())  # the link is alive before driving
    send(fw, SetWheelSpeeds(12, 12))
    t_cmd = fw.time_s
    stopped_at = None
    while fw.time_s - t_cmd < 0.5:
        fw.advance(0.001)
        if fw.drive.pulse_rates == (0.0, 0.0) and stopped_at is None:
            stopped_at = fw.time_s
    assert stopped_at is not None
    assert 0.25 <= stopped_at - t_cmd <= 0.30
    assert fw.watchdog_tripped and fw.flags & Flags.WATCHDOG_TRIPPED
    # the wheels spin down afterwards; a new command clears the flag
    fw.advance(1.0)
    assert fw.drive.measured_pulse_rates == (0, 0)
    assert send(fw, SetWheelSpeeds(5, 5))[0] == Ack(0x01)
    assert not fw.watchdog_tripped


def test_heartbeats_keep_the_command_alive():
    fw = FirmwareEmulator()
    send(fw, SetWheelSpeeds(8, 8))
    for _ in range(30):  # 3 s at 100 ms heartbeats
        fw.advance(0.1)
        send(fw, Heartbeat())
    assert fw.drive.pulse_rates == (8.0, 8.0) and not fw.watchdog_tripped


def test_estop_latches_until_cleared():
    fw = FirmwareEmulator()
    send(fw, SetWheelSpeeds(10, 10))
    fw.advance(0.2)
    assert send(fw, EmergencyStop(seq=4)) == [Ack(0x03, seq=4)]
    assert fw.drive.pulse_rates == (0.0, 0.0) and fw.drive.left.duty == 0.0
    assert send(fw, SetWheelSpeeds(5, 5, seq=5)) == [Nack(0x01, NackReason.ESTOP_LATCHED, seq=5)]
    fw.advance(0.1)
    send(fw, Heartbeat())
    assert fw.flags & Flags.ESTOP_LATCHED
    assert send(fw, ClearEmergencyStop(seq=6)) == [Ack(0x04, seq=6)]
    assert fw.drive.pulse_rates == (0.0, 0.0)  # clearing does not restart the motors
    assert send(fw, SetWheelSpeeds(5, 5, seq=7)) == [Ack(0x01, seq=7)]


def test_front_bumper_blocks_forward_motion_only():
    fw = FirmwareEmulator()
    send(fw, SetWheelSpeeds(10, 10))
    fw.advance(0.1)
    fw.set_sensors(SensorReadings(bumper_left=True))
    fw.advance(0.0081)
    assert fw.drive.pulse_rates == (0.0, 0.0)
    assert fw.flags & Flags.BUMPER_BLOCKED
    (reply,) = send(fw, SetWheelSpeeds(3, 3, seq=8))
    assert reply == Nack(0x01, NackReason.BUMPER_PRESSED, seq=8)
    assert send(fw, SetWheelSpeeds(-5, -5))[0] == Ack(0x01)  # backing off is allowed
    fw.advance(0.1)
    assert fw.drive.pulse_rates == (-5.0, -5.0)
    fw.set_sensors(SensorReadings())
    fw.advance(0.0081)
    assert not fw.flags & Flags.BUMPER_BLOCKED


def test_low_battery_flag():
    fw = FirmwareEmulator(sensors=SensorReadings(battery_motor_v=6.2))
    assert fw.flags & Flags.BATTERY_LOW
    fw.set_sensors(SensorReadings(battery_motor_v=7.4))
    assert not fw.flags & Flags.BATTERY_LOW


def test_sensor_callback_is_sampled_every_period():
    calls = []

    def source(t):
        calls.append(t)
        return SensorReadings(sonar_mm=int(1000 + 1000 * t), ir_mm=(100,) * 8, line_left=True)

    fw = FirmwareEmulator(sensor_source=source)
    fw.advance(10 * CFG.pid_period_s)
    assert len(calls) == 11  # construction + 10 periods
    assert calls[-1] == pytest.approx(10 * CFG.pid_period_s)
    (tel,) = send(fw, TelemetryRequest())
    assert tel.sonar_mm == int(1000 + 1000 * calls[-1]) and tel.line_left and tel.ir_mm[3] == 100


def test_motor_fault_on_sustained_overcurrent():
    fw = FirmwareEmulator()
    for wheel in (fw.drive.left, fw.drive.right):
        wheel.motor.load_torque_nm = 2.0  # far beyond stall torque: the wheel cannot turn
    send(fw, SetWheelSpeeds(20, 20))
    for _ in range(10):
        fw.advance(0.05)
        send(fw, Heartbeat())
    assert fw.motor_fault and fw.flags & Flags.MOTOR_FAULT
    assert fw.drive.left.duty == 0.0
    assert send(fw, SetWheelSpeeds(1, 1, seq=3)) == [Nack(0x01, NackReason.MOTOR_FAULT, seq=3)]
    send(fw, ClearEmergencyStop())
    assert not fw.motor_fault


def test_out_of_range_and_non_commands_are_refused():
    fw = FirmwareEmulator()
    assert send(fw, SetWheelSpeeds(31, 0, seq=1)) == [Nack(0x01, NackReason.OUT_OF_RANGE, seq=1)]
    assert send(fw, Ack(1, seq=2)) == [Nack(0x80, NackReason.UNKNOWN_TYPE, seq=2)]


def test_bad_version_and_unknown_type_get_nacks_crc_errors_silence():
    import struct

    from exanav.robot.protocol import cobs_encode, crc16

    def raw(version, mtype, crc_fix=0):
        body = struct.pack("<BHB", version, 42, mtype)
        return b"\x00" + cobs_encode(body + struct.pack("<H", crc16(body) ^ crc_fix)) + b"\x00"

    fw = FirmwareEmulator()
    dec = Decoder()
    (reply,) = dec.feed(b"".join(fw.receive(raw(9, 0x02))))
    assert reply == Nack(0x02, NackReason.UNSUPPORTED_VERSION, seq=42)
    (reply,) = dec.feed(b"".join(fw.receive(raw(1, 0x55))))
    assert reply == Nack(0x55, NackReason.UNKNOWN_TYPE, seq=42)
    assert fw.receive(raw(1, 0x02, crc_fix=3)) == []
    assert fw.stats.bad_frames == 3


def test_retried_command_is_answered_not_repeated():
    fw = FirmwareEmulator()
    send(fw, SetWheelSpeeds(5, 5, seq=10))
    fw.advance(0.5)
    fw.drive.left.setpoint = 1.0  # mark: a re-execution would overwrite it
    assert send(fw, SetWheelSpeeds(5, 5, seq=10)) == [Ack(0x01, seq=10)]
    assert fw.drive.left.setpoint == 1.0 and fw.stats.duplicates == 1
    # the same frame after another command, or after the retry window, is new
    send(fw, Stop(seq=11))
    send(fw, SetWheelSpeeds(5, 5, seq=10))
    assert fw.drive.pulse_rates == (5.0, 5.0)
    fw.advance(0.1)
    send(fw, Heartbeat(seq=1))
    fw.advance(1.1)
    send(fw, Heartbeat(seq=1))
    assert fw.stats.duplicates == 1 and fw.stats.heartbeats == 2


def test_set_pid_gains_and_stop():
    fw = FirmwareEmulator()
    send(fw, SetPidGains(0.1, 0.02, 0.0))
    assert fw.drive.left.pid.kp == pytest.approx(0.1) and fw.drive.right.pid.ki == pytest.approx(
        0.02
    )
    send(fw, SetWheelSpeeds(7, 7))
    fw.advance(0.1)
    send(fw, Stop())
    assert fw.drive.pulse_rates == (0.0, 0.0)


def test_observers_and_validation():
    fw = FirmwareEmulator()
    seen = []
    fw.observers.append(lambda m, r: seen.append((type(m).__name__, type(r[0]).__name__)))
    send(fw, Heartbeat())
    assert seen == [("Heartbeat", "Ack")]
    with pytest.raises(ValueError, match="dt=-1"):
        fw.advance(-1)
    fw.advance_to(0.5)
    fw.advance_to(0.2)  # the past: no-op
    assert fw.time_s == pytest.approx(0.5)


def test_emulator_runs_an_injected_drivetrain():
    from exanav.robot.drive import DriveTrain

    drive = DriveTrain(CFG)  # e.g. the simulator's
    fw = FirmwareEmulator(CFG, drive=drive)
    send(fw, SetWheelSpeeds(9, 9))
    fw.advance(0.2)
    assert fw.drive is drive and drive.periods == int(0.2 / CFG.pid_period_s + 1e-9)
    assert drive.wheel_travel_m[0] > 0
