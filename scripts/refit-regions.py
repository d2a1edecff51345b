#!/usr/bin/env python3
"""How well gates on the refit's regions tell a moving object from the static scene.

`minnav sim` logs one `expansion` line per region of high photometric residual and high sigma
at debug level (src/sim/runner.rs, `debug_expansion`): its share of moving-object pixels (from
the simulator's truth), its mean sigma, its centroid, the motion `flow::refit::fit` finds and
the truncated fit's residual (`robust_residual`, differences capped at 30 grey levels) and
shift, and the part of the fitted shift no static point makes (`indep`, px). A region is a
moving object's where at least 30 % of its pixels are. For gates a refit could use (truncated
residual at most R, mean sigma at least S, centroid at least E px from the image's edge,
unexplained shift at least I px), this prints how many regions of either kind pass, and how
many pass with a region passing the same gates in the next frame where the fitted shift put
it (centroid and shift within T px: an object keeps moving the way it moved).

    RUST_LOG=minnav::sim::runner=debug target/release/minnav sim --seed 6 --flow onnx \\
        --config F > s6.log 2>&1
    scripts/refit-regions.py s*.log

Logs are pooled; `--size WxH` is the perception image (320x240 unless given), `--dt` the
frame interval (0.05 s unless given).

With `--sigma` it reads the `sigma region` lines instead (`debug_sigma_regions`: regions of
pixels whose sigma is over 1 or 1.5 times the frame's own 99th percentile) and counts, for
gates on their median sigma and size, those of either kind, and those with a region that passes
the same gates within 15 px of their centroid in the next frame: a cue on sigma alone.
"""
import argparse
import collections
import math
import re

ANSI = re.compile(r"\x1b\[[0-9;]*m")
FIELD = re.compile(r"\b(\w+)=([-+\d.eE]+|NaN|inf)")


def regions(paths, w, h, marker=" expansion "):
    out = []
    for path in paths:
        with open(path, errors="replace") as f:
            for line in f:
                line = ANSI.sub("", line)
                if marker not in line:
                    continue
                r = {k: float(v) for k, v in FIELD.findall(line)}
                r["log"] = path
                r["frame"] = round(r["t"] * 1000)
                r["edge"] = min(r["cx"], w - r["cx"], r["cy"], h - r["cy"])
                out.append(r)
    return out


def sigma_gates(rows, step):
    if not rows:
        raise SystemExit("no `sigma region` lines: run minnav sim with RUST_LOG=minnav::sim::runner=debug")
    by_frame = collections.defaultdict(list)
    for r in rows:
        by_frame[(r["log"], r["frame"], r["times"])].append(r)
    print("times(x p99) sigma_p50>= n>= | moving static | kept next frame (15 px): moving static")
    for times in (1.0, 1.5):
        for S in (0.0, 1.0, 1.5, 2.0):
            for N in (39, 150):

                def ok(r):
                    return r["times"] == times and r["sigma_p50"] >= S and r["n"] >= N

                passed = [r for r in rows if ok(r)]
                chained = [
                    r
                    for r in passed
                    if any(
                        ok(q) and math.hypot(q["cx"] - r["cx"], q["cy"] - r["cy"]) <= 15
                        for q in by_frame[(r["log"], r["frame"] + step, times)]
                    )
                ]
                pm = sum(r["share"] >= 0.3 for r in passed)
                cm = sum(r["share"] >= 0.3 for r in chained)
                print(f"{times:>3} {S:>4} {N:>4} | {pm:>4} {len(passed) - pm:>5} | {cm:>4} {len(chained) - cm:>5}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="+")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--dt", type=float, default=0.05, help="frame interval, s")
    ap.add_argument("--sigma", action="store_true", help="the `sigma region` lines instead")
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    if args.sigma:
        sigma_gates(regions(args.logs, w, h, " sigma region "), round(args.dt * 1000))
        return
    rows = regions(args.logs, w, h)
    if not rows:
        raise SystemExit("no `expansion` lines: run minnav sim with RUST_LOG=minnav::sim::runner=debug")
    by_frame = collections.defaultdict(list)
    for r in rows:
        by_frame[(r["log"], r["frame"])].append(r)
    step = round(args.dt * 1000)
    moving = sum(r["share"] >= 0.3 for r in rows)
    print(f"{len(rows)} regions in {len(by_frame)} frames: {moving} a moving object's, {len(rows) - moving} static")
    print("R(resid<=) S(sigma>=) E(edge>=) I(indep>=) | moving static | kept next frame (T=8): moving static")
    for R in (15, 20, 25):
        for S in (0.8, 1.1, 1.5):
            for E in (0, 30):
                for I in (2.0, 3.2):

                    def ok(r):
                        return r["robust_residual"] <= R and r["sigma"] >= S and r["edge"] >= E and r["indep"] >= I

                    def kept(r, tol=8.0):
                        px, py = r["cx"] + r["robust_tx"], r["cy"] + r["robust_ty"]
                        return any(
                            ok(q)
                            and math.hypot(q["cx"] - px, q["cy"] - py) <= tol
                            and math.hypot(q["robust_tx"] - r["robust_tx"], q["robust_ty"] - r["robust_ty"]) <= tol
                            for q in by_frame[(r["log"], r["frame"] + step)]
                        )

                    passed = [r for r in rows if ok(r)]
                    pm = sum(r["share"] >= 0.3 for r in passed)
                    chained = [r for r in passed if kept(r)]
                    cm = sum(r["share"] >= 0.3 for r in chained)
                    print(
                        f"{R:>2} {S:>4} {E:>3} {I:>4} | {pm:>4} {len(passed) - pm:>5} | {cm:>4} {len(chained) - cm:>5}"
                    )


if __name__ == "__main__":
    main()
