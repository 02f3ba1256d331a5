"""``exanav sim view WORLD [--pose X Y THETA] --out FILE.png [--size WxH] [--device D]``.

Renders one camera frame of a simulated world, for humans and for bug reports. Without
``--pose`` the frame is taken from the world's documented start pose.

``exanav sim drive WORLD [--route NAME] --out DIR [--seed N]`` drives a taught route on
odometry alone (dead reckoning, the drift baseline) through :func:`exanav.pipeline.runner.run`
and writes ``trajectory.csv``, ``summary.json`` and ``trajectory.png`` into DIR.
"""

from __future__ import annotations

import argparse
import math

import cv2

from exanav.maps.atomic import atomic_write_bytes
from exanav.pipeline.cli.common import (
    add_device_argument,
    add_seed_argument,
    finite_float,
    float_in,
    output_dir,
    output_file,
    print_json,
)

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``sim`` subcommand (with its ``view`` action)."""
    parser = sub.add_parser(
        "sim",
        help="simulated worlds: render camera frames",
        description="Simulated worlds (robot/sim/worlds): campus, corridor, plaza, square.",
    )
    actions = parser.add_subparsers(dest="sim_command", metavar="ACTION")
    view = actions.add_parser(
        "view",
        help="render one camera frame of a world to a PNG",
        description="Render one camera frame of WORLD (a bundled name or a .json path).",
    )
    view.add_argument("world", metavar="WORLD", help="campus, corridor, plaza, square or a .json")
    view.add_argument(
        "--pose", nargs=3, type=finite_float, metavar=("X", "Y", "THETA"),
        help="robot pose: x, y [m] and heading THETA [deg, CCW from +x] "
        "(default: the world's start pose)",
    )
    view.add_argument("--out", type=output_file, required=True, metavar="FILE.png",
                      help="output PNG")
    view.add_argument("--size", default="320x240", choices=("320x240", "640x480"),
                      help="image size (default 320x240)")
    add_device_argument(view)
    add_seed_argument(view)
    view.set_defaults(func=_view)
    drive = actions.add_parser(
        "drive",
        help="drive a taught route on odometry alone and log the trajectories",
        description="Drive a taught route of WORLD by dead reckoning (turn-move segments on "
        "odometry, camera ignored) and write trajectory.csv, summary.json and "
        "trajectory.png to --out.",
    )
    drive.add_argument("world", metavar="WORLD", help="campus, corridor, plaza, square or a .json")
    drive.add_argument("--route", default=None, help="route name (default: the world's first)")
    drive.add_argument("--out", type=output_dir, required=True, metavar="DIR",
                       help="output directory")
    drive.add_argument("--rate", type=float_in(0.1, 100.0, "Hz"), default=15.0,
                       help="camera/control rate [Hz], 0.1 to 100 (15)")
    drive.add_argument("--speed", type=float_in(0.01, 2.0, "m/s"), default=0.3,
                       help="forward speed [m/s] (0.3)")
    drive.add_argument("--render", action="store_true",
                       help="render every camera frame too (slower; the navigator ignores them)")
    add_device_argument(drive)
    add_seed_argument(drive)
    drive.set_defaults(func=_drive)
    parser.set_defaults(func=lambda args: _no_action(parser))


def _no_action(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def _view(args: argparse.Namespace) -> int:
    from exanav.robot.sim import CameraConfig, Simulation
    from exanav.robot.types import Pose2D

    sim = Simulation(args.world, seed=args.seed, device=args.device,
                     camera=CameraConfig().with_size(args.size))
    if args.pose is None:
        pose = sim.world.start
    else:
        x, y, theta_deg = args.pose
        pose = Pose2D(x, y, math.radians(theta_deg))
        sim.check_pose(pose, "--pose")
    rgb, mask = sim.render(pose)
    ok, png = cv2.imencode(".png", rgb[:, :, ::-1])
    if not ok:
        raise ValueError(f"could not encode the frame for --out {args.out}")
    atomic_write_bytes(args.out, png.tobytes())
    print_json({
        "world": sim.world.name,
        "pose": {"x": pose.x, "y": pose.y, "theta_deg": math.degrees(pose.theta)},
        "size": args.size,
        "device": sim.device,
        "out": str(args.out),
        "on_path": sim.on_path(pose),
        "path_fraction": float(mask.mean()),
    })
    return 0


def _drive(args: argparse.Namespace) -> int:
    from exanav.pipeline.runner import RouteOdometryNavigator, run
    from exanav.robot.sim import Simulation

    sim = Simulation(args.world, seed=args.seed, device=args.device)
    name = args.route or next(iter(sim.world.routes))
    route = sim.route(name)
    nav = RouteOdometryNavigator(route.segments(sim.world.start.theta), speed_m_s=args.speed)
    log = run(nav, sim, rate_hz=args.rate, grab_frames=args.render, max_time_s=3600.0,
              meta={"world": sim.world.name, "route": name, "seed": args.seed,
                    "route_length_m": route.length_m, "navigator": "dead-reckoning"})
    end = route.waypoints[-1]
    truth = sim.true_pose
    summary = log.summary()
    summary["end_error_m"] = math.hypot(truth.x - end[0], truth.y - end[1])
    summary["end_error_percent"] = 100.0 * summary["end_error_m"] / route.length_m
    log.meta.update(end_error_m=summary["end_error_m"],
                    end_error_percent=summary["end_error_percent"])
    background, mpp = sim.world.top_view()
    g = sim.world.scene.ground
    plot = log.plot(background, mpp, g.origin_xy, routes=[route.waypoints])
    paths = log.save(args.out, plot)
    summary["files"] = {k: str(v) for k, v in paths.items()}
    print_json(summary)
    return 0
