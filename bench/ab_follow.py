"""Interleaved A/B timing of the path follower of two or more checkouts.

Absolute times on a shared machine follow its load; this script times every tree on the
same inputs in turns, so the load falls on every tree alike and the per-round ratios show
whether one tree is slower. Each ``--tree`` (a git worktree of this repository at some
commit) runs in its own worker subprocess with ``PYTHONPATH=<tree>``; the worker finds
the follower under either layout (``exanav.pipeline.path_following`` or, before the
``exanav`` namespace, ``pipeline.path_following``). The inputs cycle over the photos of
``$EXANAV_PHOTOS`` (default ``../shared/data/paths-dev/images``), resized to ``--size``;
each method's default settings with the segmenter named, the whole frame, one thread
(OpenCV and Quick shift's CPU backend).

Per round, for each method and segmenter, each tree's worker steps one untimed frame and
then ``--frames`` timed frames (the same frames for every tree); the trees' order
alternates from round to round (AB, BA, ...). After the rounds each worker steps every
photo once from a reset follower, and the commands (v, w) of the trees are compared.

Reported per tree, method and segmenter: the median and the min frame time over all
rounds, the median (and its ~95 % interval) of the per-round ratios of median frame times to the
first tree's, and the geometric mean over photos of the ratio of each photo's fastest
frame to the first tree's (a minimum over many frames is what other processes lengthen
least).

Run (the first tree is the reference of the ratios)::

    .venv/bin/python bench/ab_follow.py --tree /tmp/wt-old --tree /tmp/wt-new \\
        --rounds 8 --frames 20 --json bench/runs/ab_follow.json

A tree may also be an export without history: ``git archive C exanav kernels pipeline
robot maps | tar x -C DIR`` and ``git rev-parse --short C > DIR/COMMIT``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NoReturn

import numpy as np

PHOTOS = Path(__file__).resolve().parents[2] / "shared" / "data" / "paths-dev" / "images"
COMMAND_TOL = 1e-9
ONE_THREAD = {"EXANAV_CPU_THREADS": "1", "OMP_NUM_THREADS": "1",
              "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}  # fmt: skip


# -- worker (runs inside one tree) ------------------------------------------------------
def _follower_package(tree: Path) -> str:
    """Return the import name of ``tree``'s path-following package, or raise ValueError."""
    if (tree / "exanav" / "__init__.py").is_file():
        return "exanav.pipeline.path_following"
    if (tree / "pipeline" / "path_following" / "__init__.py").is_file():
        return "pipeline.path_following"
    raise ValueError(f"no path follower found in {tree} (neither exanav/ nor "
                     f"pipeline/path_following/)")  # fmt: skip


def load_photos(folder: Path, size: tuple[int, int]) -> list[tuple[str, np.ndarray]]:
    """Return (name, RGB image resized to ``size``) for every photo in ``folder``."""
    import cv2

    out = []
    for path in sorted(folder.iterdir()):
        if path.suffix.lower() not in (".png", ".jpg", ".jpeg"):
            continue
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is not None:
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            out.append((path.stem, cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)))
    return out


def _time_frames(follower: object, photos: list, start: int, n: int, device: str) -> list:
    """Step frames ``start .. start + n - 1`` of the photo cycle; return each time [ms]."""
    import warp as wp

    follower.step(photos[(start - 1) % len(photos)][1])  # untimed warm-up
    times = []
    for k in range(start, start + n):
        frame = photos[k % len(photos)][1]
        t0 = time.perf_counter()
        follower.step(frame)
        wp.synchronize_device(device)
        times.append(1e3 * (time.perf_counter() - t0))
    return times


def _commands(follower: object, photos: list) -> dict[str, list]:
    """Return [v, w, status] per photo, each from a reset follower."""
    out = {}
    for name, frame in photos:
        follower.reset()
        result = follower.step(frame)
        out[name] = [float(result.v), float(result.w), str(result.status)]
    return out


def worker(tree: Path, spec: dict) -> None:
    """Serve timing and command requests (one JSON line each) on stdin and stdout."""
    import importlib

    import cv2
    import warp as wp

    # Warp and the follower may print; only this process's replies go to the real stdout.
    reply = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    cv2.setNumThreads(1)
    package = importlib.import_module(_follower_package(tree))
    if not Path(package.__file__).resolve().is_relative_to(tree.resolve()):
        raise ValueError(f"{package.__name__} was imported from {package.__file__}, "
                         f"not from {tree}")  # fmt: skip
    method_config = importlib.import_module(package.__name__ + ".config").method_config
    photos = load_photos(Path(spec["photos"]), tuple(spec["size"]))
    followers = {}
    for method, segmenter in spec["cases"]:
        follower = package.PathFollower(method_config(method, segmenter=segmenter),
                                        device=spec["device"])  # fmt: skip
        for _, frame in photos:  # compile and fill caches for every photo
            follower.step(frame)
        followers[f"{method}/{segmenter}"] = follower
    print(json.dumps({"layout": package.__name__, "warp": wp.__version__,
                      "photos": [name for name, _ in photos]}), file=reply, flush=True)  # fmt: skip
    for line in sys.stdin:
        req = json.loads(line)
        follower = followers[req["case"]]
        out = (_time_frames(follower, photos, req["start"], req["n"], spec["device"])
               if req["cmd"] == "time" else _commands(follower, photos))  # fmt: skip
        print(json.dumps(out), file=reply, flush=True)


# -- driver -----------------------------------------------------------------------------
class Worker:
    """One tree's worker subprocess."""

    def __init__(self, tree: Path, spec: dict) -> None:
        self.tree = tree
        self.log = tempfile.TemporaryFile(mode="w+")
        # The tree first, then what the caller's path holds besides (warp, where it is not
        # installed); the worker checks that the follower came from the tree.
        path = os.pathsep.join([str(tree), *filter(None, [os.environ.get("PYTHONPATH")])])
        env = {**os.environ, **ONE_THREAD, "PYTHONPATH": path}
        self.proc = subprocess.Popen(
            [sys.executable, "-P", str(Path(__file__).resolve()), "--worker", str(tree),
             json.dumps(spec)],
            cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=self.log, text=True,
        )  # fmt: skip
        self.info = self._read()

    def _read(self) -> object:
        line = self.proc.stdout.readline()
        if not line:
            self.log.seek(0)
            lines = [s for s in self.log.read().splitlines() if s.strip()]
            raise SystemExit(f"ab_follow: worker for {self.tree} failed: "
                             f"{lines[-1] if lines else 'no output'}")  # fmt: skip
        return json.loads(line)

    def ask(self, **req: object) -> object:
        """Send one request and return the worker's reply."""
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self) -> None:
        """End the worker: it stops at the end of its input; killed if it does not."""
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def _commit(tree: Path) -> str:
    """Return the short commit of checkout ``tree``; exit with one line if it is none."""
    if not tree.is_dir():
        raise SystemExit(f"ab_follow: --tree {tree} is not a directory")
    stamp = tree / "COMMIT"
    if stamp.is_file() and not (tree / ".git").exists():
        # An exported tree (git archive COMMIT exanav kernels pipeline robot maps),
        # e.g. on a machine that gets a copy of the working tree without its history.
        try:
            _follower_package(tree)
        except ValueError as exc:
            raise SystemExit(f"ab_follow: {exc}") from None
        return stamp.read_text().split()[0]
    out = subprocess.run(["git", "-C", str(tree), "rev-parse", "--show-toplevel",
                          "--short", "HEAD"], capture_output=True, text=True)  # fmt: skip
    top = out.stdout.split()
    if out.returncode != 0 or Path(top[0]).resolve() != tree.resolve():
        raise SystemExit(f"ab_follow: --tree {tree} is not the root of a git checkout")
    try:
        _follower_package(tree)
    except ValueError as exc:
        raise SystemExit(f"ab_follow: {exc}") from None
    return top[1]


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _compare(checks: list[dict], names: list[str]) -> list[str]:
    """Return one line per (case, photo) where a tree's command differs from the first's."""
    diffs = []
    for case, ref in checks[0].items():
        for other, name in zip(checks[1:], names[1:], strict=True):
            for photo, (v, w, status) in ref.items():
                v2, w2, status2 = other[case][photo]
                if abs(v - v2) > COMMAND_TOL or abs(w - w2) > COMMAND_TOL or status != status2:
                    diffs.append(f"{case} {photo}: {names[0]} v={v:.12g} w={w:.12g} "
                                 f"{status}; {name} v={v2:.12g} w={w2:.12g} {status2}")  # fmt: skip
    return diffs


def _rounds(workers: list[Worker], names: list[str], cases: list[str], rounds: int,
            frames: int) -> dict[tuple[str, str], list[list[float]]]:
    """Time every case on every tree; the trees' order alternates from round to round."""
    times: dict[tuple[str, str], list[list[float]]] = {(n, c): [] for n in names for c in cases}
    for r in range(rounds):
        order = list(range(len(workers)))[:: 1 if r % 2 == 0 else -1]
        for case in cases:
            for i in order:
                ms = workers[i].ask(cmd="time", case=case, start=r * frames, n=frames)
                times[(names[i], case)].append(ms)
    return times


def _median_ci(x: list[float]) -> tuple[float, float]:
    """Distribution-free ~95 % interval of the median (order statistics; min-max if n < 10)."""
    x = sorted(x)
    k = max(int(len(x) / 2 - 0.98 * np.sqrt(len(x))), 1)
    return x[k - 1], x[len(x) - k]


def _geomean(x: np.ndarray) -> float:
    return float(np.exp(np.mean(np.log(x))))


def _photo_mins(per_round: list[list[float]], frames: int, n_photos: int) -> np.ndarray:
    """Return each photo's fastest frame [ms]; frame j of round r is photo (r*frames+j) % n."""
    mins = np.full(n_photos, np.inf)
    for r, ms in enumerate(per_round):
        for j, t in enumerate(ms):
            p = (r * frames + j) % n_photos
            mins[p] = min(mins[p], t)
    return mins


def _rows(times: dict[tuple[str, str], list[list[float]]], names: list[str],
          cases: list[str], frames: int, n_photos: int) -> list[dict]:
    """Frame times per tree and case, and their ratios to the first tree's.

    Two ratios: the median of the per-round ratios of median frame times, and the
    geometric mean over photos of the ratio of each photo's fastest frame (a minimum of
    many frames is what the load lengthens least).
    """
    rows = []
    for name in names:
        for case in cases:
            per_round, ref = times[(name, case)], times[(names[0], case)]
            every = np.concatenate(per_round)
            ratios = [np.median(a) / np.median(b) for a, b in zip(per_round, ref, strict=True)]
            mins = _photo_mins(per_round, frames, n_photos)
            ref_mins = _photo_mins(ref, frames, n_photos)
            seen = np.isfinite(ref_mins)  # photos that had a frame (every tree has the same)
            method, segmenter = case.split("/")
            rows.append({"tree": name, "method": method, "segmenter": segmenter,
                         "median_ms": float(np.median(every)), "min_ms": float(np.min(every)),
                         "ratio_median": float(np.median(ratios)),
                         "ratio_ci95": [float(v) for v in _median_ci(ratios)],
                         "ratio_min": float(np.min(ratios)), "ratio_max": float(np.max(ratios)),
                         "photo_min_ratio": _geomean(mins[seen] / ref_mins[seen]),
                         "photo_min_ms": [round(float(t), 3) if np.isfinite(t) else None
                                          for t in mins],
                         "per_round_ms": per_round})  # fmt: skip
    return rows


def run(args: argparse.Namespace) -> dict:
    """Time every tree and case in interleaved rounds; return the summary."""
    trees = [Path(t).resolve() for t in args.tree]
    commits = [_commit(t) for t in trees]
    names = [f"{t.name}@{c}" for t, c in zip(trees, commits, strict=True)]
    width, height = (int(s) for s in args.size.lower().split("x"))
    pairs = [(m, s) for m in args.methods.split(",") for s in args.segmenters.split(",")]
    cases = [f"{m}/{s}" for m, s in pairs]
    spec = {"photos": str(args.photos), "size": [width, height], "device": args.device,
            "cases": pairs}  # fmt: skip
    load_before = os.getloadavg()
    start = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    workers: list[Worker] = []
    try:
        for tree in trees:
            workers.append(Worker(tree, spec))
        times = _rounds(workers, names, cases, args.rounds, args.frames)
        checks = [{c: w.ask(cmd="check", case=c) for c in cases} for w in workers]
    finally:
        for w in workers:
            w.close()
    return {
        "date": start,
        "cpu": _cpu_model(), "cores": os.cpu_count(), "device": args.device,
        "size": args.size, "rounds": args.rounds, "frames": args.frames,
        "trees": [{"name": n, "path": str(t), "commit": c, **w.info}
                  for n, t, c, w in zip(names, trees, commits, workers, strict=True)],
        "loadavg_before": load_before, "loadavg_after": os.getloadavg(),
        "rows": _rows(times, names, cases, args.frames, len(workers[0].info["photos"])),
        "command_differences": _compare(checks, names),
        "commands": dict(zip(names, checks, strict=True)),
    }  # fmt: skip


def report(summary: dict) -> str:
    """Return the summary as a Markdown table and the same-commands check."""
    lines = [f"{summary['date']}, {summary['cpu']} ({summary['cores']} cores), "
             f"{summary['device']}, {summary['size']}, {summary['rounds']} rounds x "
             f"{summary['frames']} frames per tree, load "
             f"{summary['loadavg_before'][0]:.2f} -> {summary['loadavg_after'][0]:.2f}", "",
             "| tree | method | segmenter | median [ms] | min [ms] | ratio to first "
             "(median of rounds [95 % CI]) | per-photo min ratio |",
             "|---|---|---|---:|---:|---|---:|"]  # fmt: skip
    for r in summary["rows"]:
        lines.append(f"| {r['tree']} | {r['method']} | {r['segmenter']} | "
                     f"{r['median_ms']:.2f} | {r['min_ms']:.2f} | {r['ratio_median']:.3f} "
                     f"[{r['ratio_ci95'][0]:.3f}, {r['ratio_ci95'][1]:.3f}] | "
                     f"{r['photo_min_ratio']:.3f} |")  # fmt: skip
    diffs = summary["command_differences"]
    n = sum(len(c) for c in summary["commands"][summary["trees"][0]["name"]].values())
    lines += ["", f"same commands (v, w to {COMMAND_TOL:g}, status) on {n} (case, photo) "
              f"pairs: {'yes' if not diffs else f'{len(diffs)} differ'}", *diffs]  # fmt: skip
    return "\n".join(lines)


def _fail(message: str) -> NoReturn:
    sys.exit(f"ab_follow: {message}")


def main(argv: list[str] | None = None) -> None:
    """Parse the command line, run the rounds and print (and optionally save) the result."""
    if argv is None and len(sys.argv) == 4 and sys.argv[1] == "--worker":
        try:
            worker(Path(sys.argv[2]), json.loads(sys.argv[3]))
        except ValueError as exc:
            sys.exit(str(exc))
        return
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.error = _fail  # type: ignore[method-assign]  # one line, no usage block
    p.add_argument("--tree", action="append", required=True,
                   help="a checkout to time (repeat; the first is the ratios' reference)")
    p.add_argument("--methods", default="robust,thesis")
    p.add_argument("--segmenters", default="graph")
    p.add_argument("--size", default="320x240")
    p.add_argument("--device", default="cpu")
    p.add_argument("--rounds", type=int, default=8)
    p.add_argument("--frames", type=int, default=20, help="timed frames per tree and round")
    p.add_argument("--photos", type=Path, default=Path(os.environ.get("EXANAV_PHOTOS", PHOTOS)))
    p.add_argument("--json", type=Path, help="write the summary and every frame time here")
    args = p.parse_args(argv)
    if len(args.tree) < 2:
        p.error("give two or more --tree")
    if args.rounds < 1 or args.frames < 1:
        p.error("--rounds and --frames must be >= 1")
    if not args.photos.is_dir():
        p.error(f"no photo folder {args.photos} (set --photos or EXANAV_PHOTOS)")
    summary = run(args)
    print(report(summary))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
