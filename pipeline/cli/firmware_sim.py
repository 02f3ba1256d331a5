"""``exanav firmware-sim [--pty | --udp HOST:PORT | --socket PORT]``: an emulated ExaBot board.

Runs :class:`exanav.robot.firmware.FirmwareEmulator` in real time behind a transport so the
driver (``exanav.robot.exabot.ExaBot.open(url)``) or any implementation of ``robot/PROTOCOL.md``
can be tried without the robot. The first stdout line is where to connect: the pty path
with ``--pty`` (the default), ``udp://HOST:PORT`` with ``--udp``, ``socket://HOST:PORT``
with ``--socket``. When it ends (``--duration`` or Ctrl-C) it prints one JSON line with
its counters.

``--key FILE`` (from ``exanav keygen FILE``) makes the board obey only frames signed with
that key (``robot/PROTOCOL.md``, section 2.1); UDP needs it, or ``--insecure`` to accept
unsigned commands from anyone who can reach the port.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
import tty
from pathlib import Path

from exanav.pipeline.cli.common import (
    UsageError,
    float_in,
    int_in,
    port,
    positive_float,
    print_json,
)

__all__ = ["register"]

_log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``firmware-sim`` subcommand."""
    parser = sub.add_parser(
        "firmware-sim",
        help="run an emulated ExaBot board (pty, UDP or TCP socket)",
        description=(
            "Emulate the ExaBot board: per-motor PID at 8.1 ms on the motor model, encoders, "
            "sensors and the safety rules (250 ms watchdog, bumper, e-stop latch, low "
            "battery). The first stdout line says where to connect."
        ),
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="serve on a new pty (default)")
    where.add_argument("--udp", metavar="HOST:PORT", help="serve UDP on HOST:PORT")
    where.add_argument("--socket", metavar="PORT", type=port, help="serve TCP on 127.0.0.1:PORT")
    auth = parser.add_mutually_exclusive_group()
    auth.add_argument(
        "--key",
        type=Path,
        metavar="FILE",
        help="obey only frames signed with this key file (create it with `exanav keygen FILE`; "
        "the driver takes the same file); needed with --udp",
    )
    auth.add_argument(
        "--insecure",
        action="store_true",
        help="--udp without a key: obey unsigned frames from anyone who can reach the port",
    )
    parser.add_argument(
        "--duration", type=positive_float, default=None,
        help="stop after this many seconds (default: run)",
    )
    parser.add_argument("--sonar-mm", type=int_in(0, 65535, "mm"), default=0,
                        help="constant sonar reading [mm]")
    parser.add_argument(
        "--ir-mm", type=int_in(0, 65535, "mm"), default=0,
        help="constant reading of all 8 rangefinders [mm]",
    )
    parser.add_argument(
        "--battery-v", type=float_in(0.0, 65.535, "V"), default=7.4,
        help="motor battery voltage [V] (7.4)",
    )
    parser.add_argument("--bumper", action="store_true", help="hold the front bumpers pressed")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from exanav.robot.firmware import FirmwareEmulator, FirmwareServer, SensorReadings
    from exanav.robot.link import (
        FdTransport,
        TcpServerTransport,
        UdpServerTransport,
        parse_host_port,
    )
    from exanav.robot.signing import load_key

    if args.udp is not None and args.key is None and not args.insecure:
        raise UsageError(
            f"--udp {args.udp} needs --key FILE, or anyone on the network could drive the "
            "robot: create a key with `exanav keygen FILE` and give the same file to the "
            "driver (--robot-key FILE); --insecure accepts unsigned frames instead"
        )
    key = None if args.key is None else load_key(args.key)
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration={args.duration} must be > 0 seconds")
    for name, value, lo, hi in (
        ("--sonar-mm", args.sonar_mm, 0, 65535),
        ("--ir-mm", args.ir_mm, 0, 65535),
    ):
        if not lo <= value <= hi:
            raise ValueError(f"{name}={value} must be in {lo}..{hi} mm")
    if not 0 <= args.battery_v <= 65.535:
        raise ValueError(f"--battery-v={args.battery_v} must be in 0..65.5 V")
    sensors = SensorReadings(
        ir_mm=(args.ir_mm,) * 8,
        sonar_mm=args.sonar_mm,
        bumper_left=args.bumper,
        bumper_right=args.bumper,
        battery_motor_v=args.battery_v,
    )
    emulator = FirmwareEmulator(sensors=sensors, key=key)
    keep_open: list[int] = []
    if args.udp is not None:
        host, port = parse_host_port(args.udp)
        transport = UdpServerTransport(host, port)
        h, p = transport.address
        where = f"udp://{h}:{p}"
    elif args.socket is not None:
        transport = TcpServerTransport("127.0.0.1", args.socket)
        h, p = transport.address
        where = f"socket://{h}:{p}"
    else:
        master, slave = os.openpty()
        tty.setraw(slave)
        keep_open.append(slave)  # holding the slave open keeps the master readable
        transport = FdTransport(master)
        where = os.ttyname(slave)
    print(where, flush=True)
    server = FirmwareServer(emulator, transport, clock=time.monotonic)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    try:
        while deadline is None or time.monotonic() < deadline:
            server.poll()
    except KeyboardInterrupt:
        _log.info("firmware-sim interrupted")
    finally:
        server.stop()
        for fd in keep_open:
            os.close(fd)
    stats = emulator.stats
    print_json(
        {
            "where": where,
            "time_s": round(emulator.time_s, 3),
            "frames": stats.frames,
            "speed_commands": stats.speed_commands,
            "heartbeats": stats.heartbeats,
            "telemetry_requests": stats.telemetry_requests,
            "nacks": stats.nacks,
            "bad_frames": stats.bad_frames,
            "signing": key is not None,
            "unsigned": stats.unsigned,
            "bad_signature": stats.bad_signature,
            "replayed": stats.replayed,
            "watchdog_trips": stats.watchdog_trips,
            "estop_latched": emulator.estop_latched,
            "encoder_counts": list(emulator.drive.encoder_counts),
        }
    )
    sys.stdout.flush()
    return 0
