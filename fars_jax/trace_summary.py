"""Where the device time of a ``jax.profiler`` trace goes:
``python -m fars_jax.trace_summary TRACE [--top N]``.

TRACE is a ``perfetto_trace.json.gz`` (``jax.profiler.trace(dir,
create_perfetto_trace=True)``, as ``python -m fars_jax.bench --profile DIR`` writes) or
a folder holding one. For each device process (a GPU's ``/device:...``; on a CPU-only
trace the host's XLA threads) it prints the traced span, the time at least one kernel
ran (busy), the kernel count and mean length, and the ``--top`` kernels by total time.
A small busy fraction with thousands of microsecond kernels is launch latency; a busy
device with a few long kernels is compute or memory.
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any


def find_trace(path: Path) -> Path:
    """``path`` itself, or the newest ``perfetto_trace.json.gz`` below it."""
    if path.is_file():
        return path
    found = sorted(
        path.rglob("perfetto_trace.json.gz"), key=lambda p: p.stat().st_mtime
    )
    if not found:
        raise FileNotFoundError(f"no perfetto_trace.json.gz under {path}")
    return found[-1]


def _union_length(intervals: list[tuple[float, float]]) -> float:
    total, end = 0.0, float("-inf")
    for a, b in sorted(intervals):
        if b <= end:
            continue
        total += b - max(a, end)
        end = b
    return total


def summarize(events: list[dict[str, Any]], top: int = 15) -> list[dict[str, Any]]:
    """Per device process: span_us, busy_us, kernels, mean_us and the top kernels
    ``[(name, total_us, count)]``. Device processes are those named ``/device:*``;
    without any (a CPU trace), the host's XLA threads are taken."""
    names = {
        e["pid"]: e["args"]["name"]
        for e in events
        if e.get("ph") == "M" and e.get("name") == "process_name"
    }
    threads = {
        (e["pid"], e.get("tid")): e["args"]["name"]
        for e in events
        if e.get("ph") == "M" and e.get("name") == "thread_name"
    }
    devices = {pid for pid, n in names.items() if n.startswith("/device:")}

    def is_kernel(e: dict[str, Any]) -> bool:
        if devices:
            return e["pid"] in devices
        return "XLAEigen" in threads.get((e["pid"], e.get("tid")), "")

    by_pid: dict[Any, list[dict[str, Any]]] = defaultdict(list)
    for e in events:
        if e.get("ph") == "X" and "dur" in e and is_kernel(e):
            by_pid[e["pid"]].append(e)
    out = []
    for pid, evs in sorted(by_pid.items(), key=lambda kv: str(kv[0])):
        intervals = [(float(e["ts"]), float(e["ts"]) + float(e["dur"])) for e in evs]
        per_name: dict[str, list[float]] = defaultdict(lambda: [0.0, 0])
        for e in evs:
            acc = per_name[e["name"]]
            acc[0] += float(e["dur"])
            acc[1] += 1
        span = max(b for _, b in intervals) - min(a for a, _ in intervals)
        busy = _union_length(intervals)
        ranked = sorted(per_name.items(), key=lambda kv: -kv[1][0])[:top]
        out.append(
            {
                "process": names.get(pid, str(pid)),
                "span_us": span,
                "busy_us": busy,
                "kernels": len(evs),
                "mean_us": sum(b - a for a, b in intervals) / len(evs),
                "top": [(n, t, int(c)) for n, (t, c) in ranked],
            }
        )
    return out


def format_summary(rows: list[dict[str, Any]]) -> str:
    lines = []
    for r in rows:
        frac = r["busy_us"] / r["span_us"] if r["span_us"] else 0.0
        lines += [
            f"{r['process']}: span {r['span_us'] / 1e3:.2f} ms, busy "
            f"{r['busy_us'] / 1e3:.2f} ms ({frac:.0%}), {r['kernels']} kernels, mean "
            f"{r['mean_us']:.1f} us",
            f"  {'total ms':>9} {'count':>7} {'mean us':>8}  kernel",
        ]
        for name, total, count in r["top"]:
            lines.append(
                f"  {total / 1e3:9.2f} {count:7d} {total / count:8.1f}  {name[:90]}"
            )
    return "\n".join(lines) if lines else "no kernel events in the trace"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m fars_jax.trace_summary",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("trace", type=Path, help="perfetto_trace.json.gz or a folder")
    p.add_argument("--top", type=int, default=15, help="kernels listed (default 15)")
    a = p.parse_args(argv)
    if a.top < 1:
        p.error(f"--top must be >= 1, got {a.top}")
    try:
        path = find_trace(a.trace)
        with gzip.open(path, "rt") as f:
            data = json.load(f)
    except (FileNotFoundError, OSError, json.JSONDecodeError) as err:
        print(f"trace_summary: cannot read {a.trace}: {err}", file=sys.stderr)
        return 2
    events = data["traceEvents"] if isinstance(data, dict) else data
    print(f"{path}")
    print(format_summary(summarize(events, a.top)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
