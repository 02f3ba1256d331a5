"""``exanav demo``: the whole system in the simulator, no hardware and no downloads.

In the ``campus`` world a scripted operator teaches the hybrid route ``demo`` (thesis
chapter 7: path following on the south path, landmarks where the robot turns and in the
west plaza), then the robot replays it for 3 loops from 0.6 m right of the taught start.
The perception kernels are also timed on a bundled photograph. The report folder
(``--out``, default ``demo-output``) gets ``report.md`` (what was done, the final error of
each loop, the map's size, per-stage latency on the device used, the kernel timings), a
trajectory plot, a path-following overlay strip (figure 4.5), a landmark-replay overlay
with its histogram (figure 5.2), the kernels' overlay, and the hybrid map in ``maps/``.
"""

from __future__ import annotations

import argparse
import time
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from exanav.pipeline.cli._imagefiles import check_image_file
from exanav.pipeline.cli._view import add_view_arguments, open_view
from exanav.pipeline.cli.common import (
    add_device_argument,
    add_seed_argument,
    input_file,
    int_in,
    name_text,
    output_dir,
)

if TYPE_CHECKING:
    from exanav.pipeline.demo.session import DemoSettings
    from exanav.pipeline.view import LiveView

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    parser = sub.add_parser(
        "demo",
        help="teach and replay a hybrid route in the simulator; write a report folder",
        description=__doc__,
    )
    parser.add_argument("--out", type=output_dir, default=Path("demo-output"),
                        help="report folder (demo-output)")
    parser.add_argument("--world", type=name_text, default="campus",
                        help="simulator world (campus)")
    parser.add_argument("--route", type=name_text, default="demo",
                        help="a route of the world with hybrid primitives (demo)")
    parser.add_argument("--loops", type=int_in(1, 100), default=3,
                        help="loops replayed; more than 1 needs a closed route (3)")
    parser.add_argument(
        "--edge-end", choices=("odometry", "open-area"), default="open-area",
        help="how the replay ends an edge: at its recorded odometric length (the "
             "thesis's rule) or where the open area is seen ahead (open-area, the "
             "replay's default)")
    add_seed_argument(parser)
    parser.add_argument("--image", type=input_file, default=None,
                        help="another RGB image for the kernel timings (a bundled photo)")
    parser.add_argument("--repeat", type=int_in(1, 10000), default=20,
                        help="timed repetitions per kernel stage (20)")
    add_device_argument(parser)
    add_view_arguments(parser)
    parser.set_defaults(func=_main)


def _load_image(path: Path | None) -> tuple[np.ndarray, str]:
    if path is None:
        ref = resources.files("exanav.pipeline.data") / "demo_gravel_path.png"
        data = np.frombuffer(ref.read_bytes(), np.uint8)
        name = "bundled demo_gravel_path.png"
    else:
        if not path.is_file():
            raise FileNotFoundError(f"--image {path}: no such file; give an RGB image file")
        check_image_file(path, f"--image {path}")
        data = np.fromfile(path, np.uint8)
        name = str(path)
    bgr = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"--image {name}: not a readable image (PNG/JPEG expected)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), name


def _say(text: str) -> None:
    print(f"exanav demo: {text}", flush=True)


def _command(args: argparse.Namespace, device: str) -> str:
    """Return the command line that reproduces this run, every choice spelled out."""
    image = f" --image {args.image}" if args.image else ""
    return (f"exanav demo --world {args.world} --route {args.route} --loops {args.loops} "
            f"--edge-end {args.edge_end} --seed {args.seed}{image} --repeat {args.repeat} "
            f"--device {device}")


def _main(args: argparse.Namespace) -> int:
    from exanav import kernels
    from exanav.pipeline.demo.session import DemoSettings, check_route

    settings = DemoSettings(world=args.world, route=args.route, loops=args.loops,
                            seed=args.seed, edge_end=args.edge_end)
    check_route(settings)  # a bad --world/--route/--loops fails before anything runs
    image, image_name = _load_image(args.image)
    device = kernels.resolve_device(args.device)
    args.out.mkdir(parents=True, exist_ok=True)
    view = open_view(args)  # serves both phases; closed when the demo ends
    try:
        return _run(args, settings, image, image_name, device, view)
    finally:
        if view is not None:
            view.close()


def _run(args: argparse.Namespace, settings: DemoSettings, image: np.ndarray, image_name: str,
         device: str, view: LiveView | None) -> int:
    """Teach, replay, time the kernels and write the report; return the exit status."""
    import warp as wp

    from exanav.pipeline.demo.kernel_table import kernel_table, time_kernels
    from exanav.pipeline.demo.report import (
        device_description,
        report_markdown,
        save_map,
        write_pictures,
        write_report,
    )
    from exanav.pipeline.demo.session import replay_phase, teach_phase

    words = device_description(device)
    t0 = time.perf_counter()
    with wp.ScopedDevice(device):
        _say(f"teach: world {settings.world}, route {settings.route} on {words}: a scripted "
             "operator drives the route's primitives")
        taught = teach_phase(settings, device=device, view=view)
        info = save_map(args.out, taught)  # kept even if the replay fails
        edges = ", ".join(f"{e.name} {e.length_m:.2f} m" for e in info.edges)
        _say(f"teach: done in {taught.wall_s:.0f} s, {taught.frames} frames; edges {edges}; "
             f"map {info.path} ({info.bytes} bytes)")
        _say(f"replay: loop 1 of {settings.loops} from {settings.start_right_m:g} m right "
             "of the taught start")
        replayed = replay_phase(taught, device=device, progress=_say, view=view)
        errors = ", ".join(f"{e:.3f}" for e in replayed.loop_errors_m)
        _say(f"replay: {replayed.status} after {replayed.wall_s:.0f} s, {replayed.frames} "
             f"frames; final error per loop [m]: {errors}")
        _say(f"report: kernel timings on {image_name} ({args.repeat} repetitions)")
        overlay, timings, facts = time_kernels(image, device=device, repeat=args.repeat)
    write_pictures(args.out, taught, replayed, overlay)
    text = report_markdown(taught, replayed, info, device=words,
                           kernels_md=f"Input: {image_name}.\n\n" + kernel_table(timings, facts),
                           command=_command(args, device))
    path = write_report(args.out, text)
    _say(f"done in {time.perf_counter() - t0:.0f} s")
    print(f"report: {path}")
    if replayed.status != "done":
        _say(f"the replay did not finish ({replayed.failure or replayed.status}); the report "
             "says where it stopped")
        return 1
    return 0
