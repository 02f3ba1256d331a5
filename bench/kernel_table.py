"""Turn pytest-benchmark JSONs of the kernel benchmarks into the RESULTS.md kernel table.

Usage: python bench/kernel_table.py BENCH.json [BENCH2.json ...] [RESULTS.md]
Each JSON is one run (one machine, one device); the table gets a Warp column, a peer
column and a ratio per run. Rewrites only the section between the ``kernels`` markers.
"""

from __future__ import annotations

import json
import re
import sys
from collections import defaultdict
from pathlib import Path

BEGIN, END = "<!-- kernels:begin -->", "<!-- kernels:end -->"


def _run_rows(data: dict) -> tuple[str, dict[tuple[str, str], dict[str, object]]]:
    """Return the device alias of one run and its rows: kernel/size -> warp, peer times."""
    rows: dict[tuple[str, str], dict[str, object]] = defaultdict(dict)
    alias = "cpu"
    for b in data["benchmarks"]:
        group = b["group"] or b["name"]
        if " " not in group or group.startswith("quickshift stages"):
            continue
        kernel, size = group.split(" ", 1)
        info = b.get("extra_info", {})
        ms = b["stats"]["median"] * 1e3
        name = b["name"]
        if "numpy_roundtrip" in name or "two_threads" in name:
            continue
        if name.startswith(("test_warp[", "test_quickshift_warp[")):
            alias = info.get("device_alias", "cpu")
            rows[(kernel, size)]["warp"] = ms
            rows[(kernel, size)]["device"] = info.get("device", alias)
        else:
            rows[(kernel, size)]["peer"] = ms
            rows[(kernel, size)]["peer_name"] = info.get("device", "peer")
    return alias, rows


def table(runs: list[dict]) -> str:
    """Return the Markdown section for one or more benchmark JSONs."""
    parsed = [_run_rows(d) for d in runs]
    keys = sorted({k for _, rows in parsed for k in rows})
    notes = []
    head = ["kernel", "size"]
    for data, (alias, rows) in zip(runs, parsed, strict=True):
        cpu = data["machine_info"].get("cpu", {}).get("brand_raw", "?")
        device = next((r["device"] for r in rows.values() if "device" in r), alias)
        commit = data.get("commit_info", {}).get("id", "")[:7]
        notes.append(f"`{alias}`: {device} (host CPU {cpu}, commit {commit})")
        head += [f"warp {alias}", f"peer ({alias} run)", f"ratio {alias}"]
    lines = [
        "## Kernels, median ms per call",
        "",
        "`pytest bench/test_bench_kernels.py bench/test_bench_quickshift.py --device D "
        "--benchmark-json=F`, then `python bench/kernel_table.py F...`. Runs: "
        + "; ".join(notes) + ". A Warp CPU launch runs on one core; `ratio` = Warp / the "
        "peer timed in the same run (OpenCV, scikit-image or NumPy on that run's host).",
        "",
        "| " + " | ".join(head) + " |",
        "|---|---|" + "---:|" * (len(head) - 2),
    ]
    for key in keys:
        cells = [key[0], key[1]]
        for _, rows in parsed:
            r = rows.get(key, {})
            warp, peer = r.get("warp"), r.get("peer")
            cells += [f"{warp:.3f}" if warp else "", f"{peer:.3f}" if peer else "",
                      f"{warp / peer:.2f}" if warp and peer else ""]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    """Rewrite the kernels section of RESULTS.md from benchmark JSONs."""
    args = argv[1:]
    if not args:
        raise SystemExit("usage: python bench/kernel_table.py BENCH.json [...] [RESULTS.md]")
    results = Path(__file__).with_name("RESULTS.md")
    if args[-1].endswith(".md"):
        results = Path(args.pop())
    runs = [json.loads(Path(a).read_text()) for a in args]
    text = results.read_text() if results.exists() else "# Benchmark results\n"
    section = f"{BEGIN}\n{table(runs)}\n{END}"
    if BEGIN in text:
        pattern = re.escape(BEGIN) + ".*?" + re.escape(END)
        text = re.sub(pattern, lambda _: section, text, flags=re.S)
    else:
        text = text.rstrip() + "\n\n" + section + "\n"
    results.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
