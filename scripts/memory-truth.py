#!/usr/bin/env python3
"""Summarise the simulator's memory debug lines against the truth.

    RUST_LOG=minnav::sim=debug target/release/minnav sim --seed 1 --flow onnx > LOG 2>&1
    scripts/memory-truth.py LOG [LOG ...]

Per log, from the lines `memory against truth` (what the memory holds, each frame): the mean
number of remembered points, the share within 0.2 m of a surface, and the same for the points
within 0.6 m of the vehicle; from the lines `near points against truth` (what each frame adds):
the share of near points whose true depth is within 0.3 m, and of the near points read nearer
than 0.7 m, the share that are phantoms, how many of those lie in the image's lower third, and
the median over frames of their true depth and flow error.
"""
import re
import statistics
import sys

ANSI = re.compile(r"\x1b\[[0-9;]*m")
FIELD = re.compile(r"(\w+)=([-+\d.eE]+|NaN|inf)\b")


def lines(path, tag):
    with open(path, errors="replace") as f:
        for line in f:
            line = ANSI.sub("", line)
            if tag in line:
                yield {k: float(v) for k, v in FIELD.findall(line) if v not in ("NaN",)}


def pct(a, b):
    return f"{100.0 * a / b:.0f} %" if b else "-"


def summarise(path):
    mem = list(lines(path, "memory against truth"))
    near = list(lines(path, "near points against truth"))
    if not mem and not near:
        sys.exit(f"{path}: no 'memory against truth' or 'near points against truth' lines; "
                 "run the simulator with RUST_LOG=minnav::sim=debug and a flow other than the oracle's")
    s = lambda rows, k: sum(r.get(k, 0.0) for r in rows)
    print(path)
    if mem:
        n = len(mem)
        print(f"  memory, {n} frames: {s(mem, 'points') / n:.0f} points, {pct(s(mem, 'real'), s(mem, 'points'))} on a surface; "
              f"within 0.6 m of the vehicle {s(mem, 'near') / n:.1f}, {pct(s(mem, 'near_real'), s(mem, 'near'))} on a surface")
    if near:
        with_close = [r for r in near if r.get("close_phantom", 0) > 0]
        med = lambda k: statistics.median(r[k] for r in with_close) if with_close else float("nan")
        print(f"  near points, {len(near)} frames: {s(near, 'points'):.0f}, {pct(s(near, 'real'), s(near, 'points'))} real; "
              f"read nearer than 0.7 m {s(near, 'close'):.0f}, {pct(s(near, 'close_phantom'), s(near, 'close'))} phantoms, "
              f"{pct(s(near, 'close_phantom_lower_third'), s(near, 'close_phantom'))} of those in the lower third, "
              f"true depth {med('close_phantom_true_depth'):.2f} m, flow error {med('close_phantom_error_px'):.2f} px")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for p in sys.argv[1:]:
        summarise(p)
