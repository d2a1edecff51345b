#!/usr/bin/env python3
"""Summarise a simulated flight's flow against the truth, from its debug log.

    RUST_LOG=minnav=debug minnav sim --seed 5 --flow onnx --config C 2>&1 | scripts/against-truth.py [--until T]

Reads the `against truth` lines (`sim::runner`, one per frame: the estimated flow's end-point
error `epe`, its median error `median_error` and the true flow's median length
`median_true_px`, all in pixels of the flow the estimator gave) and prints the frames read and
the medians over them of each, and of the median error per pixel of true flow. --until T: only
the frames before T seconds of flight (two flights agree only until their first different
decision).
"""
import argparse
import re
import statistics
import sys


def main(argv=None):
    a = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("--until", type=float, default=float("inf"), help="only frames before this flight time (s)")
    args = a.parse_args(argv)
    rows = []
    for line in sys.stdin:
        if " against truth t=" not in line or "epe=" not in line:
            continue
        line = re.sub(r"\x1b\[[0-9;]*m", "", line)
        t = float(re.search(r" t=([0-9.]+)", line).group(1))
        if t >= args.until:
            continue
        field = lambda k: float(re.search(rf"\b{k}=([0-9.eE+-]+)", line).group(1))
        rows.append((field("epe"), field("median_error"), field("median_true_px")))
    if not rows:
        sys.exit("error: no `against truth` lines: run the flight with RUST_LOG=minnav=debug and an estimated flow (--flow onnx, dis or farneback)")
    med = lambda i: statistics.median(r[i] for r in rows)
    rel = statistics.median(r[1] / r[2] for r in rows if r[2] > 0)
    print(f"{len(rows)} frames: median epe {med(0):.3f} px, median error {med(1):.3f} px, "
          f"median true flow {med(2):.3f} px, median error per px of true flow {rel:.3f}")


if __name__ == "__main__":
    main()
