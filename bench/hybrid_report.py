"""Tabulate ``exanav experiment hybrid`` over seeds (the tables of docs/HYBRID.md).

Usage::

    for s in 0 1 2 3 4 5 6 7; do exanav experiment hybrid --seed $s --json > runs/$s.json; done
    python -m bench.hybrid_report runs/*.json --out bench/runs/hybrid

writes ``hybrid_seeds.md`` (per seed: the loop errors, the map sizes, the straight-edge
lateral errors of the hybrid and the landmark-only replays) and ``hybrid_seeds.json``
(the seeds' results, merged) into ``--out``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
from pathlib import Path
from typing import Any

from exanav.maps.atomic import atomic_write_text


def _cm(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.2f}"


def table(results: list[dict[str, Any]]) -> str:
    """Return the Markdown tables of the seeds' results."""
    rows = sorted(results, key=lambda r: r["seed"])
    loops = max(len(r["loops"]) for r in rows)
    head = " | ".join(f"loop {k + 1} cm" for k in range(loops))
    out = [f"| seed | status | {head} | shrinks | hybrid map bytes | landmark-only bytes | ratio |",
           "|---:|---|" + "---:|" * loops + "---|---:|---:|---:|"]
    for r in rows:
        errs = [loop["final_error_m"] for loop in r["loops"]]
        shrinks = all(b < a for a, b in itertools.pairwise(errs))
        out.append(f"| {r['seed']} | {r['status']} | " + " | ".join(_cm(e) for e in errs)
                   + f" | {'yes' if shrinks else 'no'} | {r['map_bytes']} | "
                   f"{r.get('landmark_only_map_bytes', '-')} | "
                   + (f"{r['map_ratio']:.1f} |" if "map_ratio" in r else "- |"))
    means = []
    for k in range(loops):
        col = [r["loops"][k]["final_error_m"] for r in rows if len(r["loops"]) > k]
        means.append(f"loop {k + 1} mean {_cm(statistics.mean(col))} cm, worst "
                     f"{_cm(max(col))} cm")
    out.append(f"\nOver {len(rows)} seeds: " + "; ".join(means) + ".")
    out += ["", "| seed | hybrid lateral rms cm | hybrid max cm | landmark-only rms cm "
            "| landmark-only max cm |", "|---:|---:|---:|---:|---:|"]
    for r in rows:
        h, lo = r["straight"]["hybrid"], r["straight"].get("landmark_only", {})
        out.append(f"| {r['seed']} | {_cm(h['lateral_rms_m'])} | {_cm(h['lateral_max_m'])} | "
                   f"{_cm(lo.get('lateral_rms_m'))} | {_cm(lo.get('lateral_max_m'))} |")
    edges = [e["length_m"] for r in rows for e in r["edges"]]
    out.append(f"\nedge lengths recorded: {min(edges):.2f} to {max(edges):.2f} m")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Read the seeds' JSON files and write the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path, help="JSON of exanav experiment hybrid")
    parser.add_argument("--out", type=Path, required=True, help="folder for the tables")
    args = parser.parse_args(argv)
    results = []
    for f in args.files:
        try:
            results.append(json.loads(f.read_text()))
        except (OSError, ValueError) as exc:
            parser.error(f"{f}: not a readable result ({exc})")
    text = table(results)
    atomic_write_text(args.out / "hybrid_seeds.md", text)
    atomic_write_text(args.out / "hybrid_seeds.json",
                      json.dumps(sorted(results, key=lambda r: r["seed"]), indent=1) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
