"""``exanav maps [show NAME]``: list the landmark and hybrid maps, or summarise one.

The listing never fails as a whole because of one bad file: the readable maps are listed
and every file that cannot be read is named with its one-line error (on stderr beside the
table, in ``"bad"`` with ``--json``).
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from exanav.pipeline.cli.common import maps_dir, print_json

if TYPE_CHECKING:
    from exanav.maps.store import HybridMapInfo, MapInfo

__all__ = ["add_maps_dir_argument", "register"]


def add_maps_dir_argument(parser: argparse.ArgumentParser, default: object = None) -> None:
    """Add ``--maps-dir DIR`` (default: $EXANAV_MAPS_DIR or the user's data dir)."""
    parser.add_argument(
        "--maps-dir",
        type=maps_dir,
        default=default,
        help="maps directory (default: $EXANAV_MAPS_DIR, else ~/.local/share/exanav/maps)",
    )


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``maps`` subcommand."""
    parser = sub.add_parser(
        "maps",
        help="list landmark and hybrid maps, or show one",
        description="List the landmark and hybrid maps in the maps directory; 'maps show "
        "NAME' summarises one (a landmark map's segments, or a hybrid map's route steps, "
        "with lengths, landmarks and bytes).",
    )
    add_maps_dir_argument(parser)
    parser.add_argument("--json", action="store_true", help="print JSON")
    actions = parser.add_subparsers(dest="maps_action", metavar="ACTION")
    show = actions.add_parser("show", help="summarise one map")
    show.add_argument("name", help="map name")
    # SUPPRESS: do not overwrite a value given before 'show' (exanav maps --maps-dir D show N)
    add_maps_dir_argument(show, default=argparse.SUPPRESS)
    show.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help="print JSON")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from exanav.maps.store import HybridMapInfo, MapStore

    store = MapStore(args.maps_dir)
    if getattr(args, "maps_action", None) == "show":
        info = store.info(args.name)
        if args.json:
            print_json(info.as_dict())
        elif isinstance(info, HybridMapInfo):
            _print_hybrid(info)
        else:
            _print_landmark(info)
        return 0
    listing = store.scan()
    if args.json:
        print_json(
            {
                "maps_dir": str(store.root),
                "maps": [i.as_dict() for i in listing.maps],
                "bad": [b.as_dict() for b in listing.bad],
            }
        )
        return 0
    for bad in listing.bad:
        print(f"exanav maps: cannot read map {bad.name!r}: {bad.error}", file=sys.stderr)
    if not listing.maps:
        print(f"no maps in {store.root}; teach one with 'exanav teach --map NAME --sim WORLD'")
        return 0
    print(f"maps in {store.root}")
    print(f"{'name':<20} {'kind':<8} {'length_m':>9} {'landmarks':>9} {'bytes':>9}  contents")
    for i in listing.maps:
        if isinstance(i, HybridMapInfo):
            contents = f"{len(i.nodes)} nodes, {len(i.edges)} edges, {len(i.route)} steps"
        else:
            contents = f"{i.segments} segments"
        print(
            f"{i.name:<20} {i.kind:<8} {i.length_m:>9.2f} {i.landmarks:>9} {i.bytes:>9}  {contents}"
        )
    return 0


def _print_landmark(info: MapInfo) -> None:
    print(f"map {info.name}  (landmark, {info.format}, {info.bytes} bytes, {info.scheme})")
    print(f"path      {info.path}")
    print(f"segments  {info.segments}, {info.length_m:.2f} m, {info.landmarks} landmarks")
    print(f"{'segment':>7}  {'length_m':>8}  {'landmarks':>9}")
    for i, (s, n) in enumerate(zip(info.segment_lengths_m, info.segment_landmarks, strict=True)):
        print(f"{i:>7}  {s:>8.2f}  {n:>9}")


def _print_hybrid(info: HybridMapInfo) -> None:
    nodes = {n.name: n for n in info.nodes}
    edges = {e.name: e for e in info.edges}
    node_bytes = info.bytes - info.manifest_bytes
    print(
        f"map {info.name}  (hybrid, {info.scheme}, {len(info.nodes)} nodes, "
        f"{len(info.edges)} edges, {info.bytes} bytes: manifest {info.manifest_bytes}, "
        f"node maps {node_bytes})"
    )
    print(f"path      {info.path}")
    walk = "closed (can loop)" if info.closed else "open"
    print(f"route     {len(info.route)} steps, {walk}")
    print(
        f"{'step':>4}  {'kind':<4}  {'name':<16}  {'from -> to':<24}  {'length_m':>8}  "
        f"{'landmarks':>9}  {'bytes':>7}"
    )
    for i, step in enumerate(info.route):
        if step.kind == "edge":
            e = edges[step.name]
            print(
                f"{i:>4}  edge  {e.name:<16}  {e.source + ' -> ' + e.target:<24}  "
                f"{e.length_m:>8.2f}  {'':>9}  {'':>7}  {e.recorded}"
            )
        else:
            n = nodes[step.name]
            if n.taught:
                print(
                    f"{i:>4}  node  {n.name:<16}  {'':<24}  {n.length_m:>8.2f}  "
                    f"{n.landmarks:>9}  {n.bytes:>7}  {n.segments} segments"
                )
            else:
                print(
                    f"{i:>4}  node  {n.name:<16}  {'':<24}  {'-':>8}  {'-':>9}  {'-':>7}  untaught"
                )
    print(
        f"total     {info.length_m:.2f} m: path following {info.path_length_m:.2f} m, "
        f"landmark replay {info.landmark_length_m:.2f} m; {info.landmarks} landmarks"
    )
    if info.untaught_nodes:
        print(f"untaught  {', '.join(info.untaught_nodes)} (no landmarks yet: teach before replay)")
