#!/usr/bin/env python3
"""Summarise how an estimated flow compares with the simulator's truth in closed loop.

`minnav sim` logs one `against truth` line per frame at debug level when its flow is not the
oracle (src/sim/runner.rs, `debug_against_truth`): the estimate's EPE and median error, the
median true flow magnitude (rotation removed) beside the free-space threshold, the estimate's
median sigma, and the detector candidate each field gives. This prints percentiles of those and
how often each field has a candidate:

    RUST_LOG=minnav::sim=debug target/release/minnav sim --seed 0 --flow onnx 2>&1 \\
        | scripts/against-truth.py

Several logs may be given as files instead of stdin; they are pooled. `--until T` reads only
the frames before T s of flight (two flights of one seed agree until their first different
decision). The row `error_per_true_px` is each frame's median error over its median true flow.
"""
import re
import sys

KEYS = ["epe", "median_error", "median_true_px", "free_threshold_px", "median_sigma"]
ANSI = re.compile(r"\x1b\[[0-9;]*m")


def rows(lines):
    for line in lines:
        line = ANSI.sub("", line)
        # The line `against truth` itself, not `memory against truth` and the like.
        if ": against truth " not in line:
            continue
        vals = {}
        for k in KEYS:
            m = re.search(rf"\b{k}=([-+\d.eE]+|NaN|inf)", line)
            if m is None:
                raise SystemExit(f"error: a line lacks {k}=: {line.strip()[:200]}")
            vals[k] = float(m.group(1))
        m = re.search(r" t=([-+\d.eE]+)", line)
        vals["t"] = float(m.group(1)) if m else 0.0
        vals["candidate_est"] = "candidate_est=Some" in line
        vals["candidate_true"] = "candidate_true=Some" in line
        yield vals


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def main(argv):
    until = float("inf")
    if "--until" in argv:
        i = argv.index("--until")
        try:
            until = float(argv[i + 1])
        except (IndexError, ValueError):
            raise SystemExit("error: --until needs a flight time in seconds, e.g. --until 12")
        argv = argv[:i] + argv[i + 2 :]
    if argv:
        lines = []
        for p in argv:
            try:
                with open(p) as f:
                    lines.extend(f)
            except OSError as e:
                raise SystemExit(f"error: cannot read {p}: {e}")
    else:
        lines = sys.stdin
    rs = [r for r in rows(lines) if r["t"] < until]
    if not rs:
        raise SystemExit(
            "error: no `against truth` lines: run `minnav sim` with RUST_LOG=minnav::sim=debug and a "
            "flow other than oracle (--flow dis or onnx)"
        )
    print(f"{len(rs)} frames")
    print(f"{'':20} {'p10':>8} {'p50':>8} {'p90':>8}")
    for k in KEYS:
        xs = [r[k] for r in rs]
        print(f"{k:20} {pct(xs, 0.1):8.3f} {pct(xs, 0.5):8.3f} {pct(xs, 0.9):8.3f}")
    xs = [r["median_error"] / r["median_true_px"] for r in rs if r["median_true_px"] > 0]
    if xs:
        print(f"{'error_per_true_px':20} {pct(xs, 0.1):8.3f} {pct(xs, 0.5):8.3f} {pct(xs, 0.9):8.3f}")
    est = sum(r["candidate_est"] for r in rs) / len(rs)
    tru = sum(r["candidate_true"] for r in rs) / len(rs)
    print(f"frames with a detector candidate: estimate {100 * est:.1f} %, truth {100 * tru:.1f} %")


if __name__ == "__main__":
    main(sys.argv[1:])
