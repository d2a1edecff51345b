#!/usr/bin/env python3
"""Summarise each throw of a simulated flight: when it was seen, how it was dodged, how it ended.

`minnav sim` at debug level logs the throw (`thrown`, src/sim/scene.rs), each frame's flow
against the truth (`against truth`: whether the true flow gives a detector candidate), the
detector's candidates (`candidate`) and each dodge (`pilot: dodge`, with the manoeuvre's push,
and `dodge in a frame: straight back` just before it when the vehicle was in the plane of a hole
it was passing). For each throw this prints, in seconds after it: the first frame whose true
flow gives a candidate, the first candidate of the detector, and each dodge started within
1.2 s, with the push and how much of it goes across the object's arrival. The arrival is the
line of sight the dodge was planned on (camera looking along the heading, level), falling 0.7
times its closing speed, as `dodge.arrival_fall_ratio` takes it (`across_los`: with no fall).
The flight's outcome ends each log; where a thrown object hit the vehicle, a last line gives
how long after the last throw before the end (the log's `time:` line) and how far from its
launch point, horizontally, the hit was.

    RUST_LOG=minnav=debug target/release/minnav sim --seed 10 --flow onnx 2>&1 \\
        | scripts/throw-trace.py

Several logs may be given as files instead of stdin; each is summarised on its own.
"""
import math
import re
import sys

ANSI = re.compile(r"\x1b\[[0-9;]*m")
FALL_RATIO = 0.7
WINDOW_S = 1.2


def num(line, key):
    m = re.search(r"\b" + key + r"=(-?[0-9.]+(?:e-?[0-9]+)?)", line)
    return float(m.group(1)) if m else None


def vec(line, key):
    m = re.search(key + r"[:=] ?\[+([^\]]*)\]", line)
    return [float(v) for v in m.group(1).split(",")] if m else None


def across(accel, centre, fall):
    """How much of `accel` (NED) goes across the arrival of an object seen at `centre`."""
    los = [1.0, centre[0], centre[1]]
    n = math.sqrt(sum(v * v for v in los))
    w = [-los[0] / n, -los[1] / n, -los[2] / n + fall]
    n = math.sqrt(sum(v * v for v in w))
    w = [v / n for v in w]
    d = sum(a * b for a, b in zip(accel, w))
    return math.sqrt(max(sum(a * a for a in accel) - d * d, 0.0))


def summarise(name, lines):
    lines = [ANSI.sub("", l) for l in lines]
    throws = sorted({num(l, "t") for l in lines if ": thrown " in l})
    outcome = next((l.strip() for l in reversed(lines) if l.startswith("outcome")), "outcome: (none in the log)")
    print(f"{name}: {len(throws)} throw(s)")
    for t0 in throws:
        true_seen = seen = None
        dodges = []
        for i, l in enumerate(lines):
            t = num(l, "t")
            if t is None or t < t0 or t > t0 + WINDOW_S:
                continue
            if ": against truth " in l and true_seen is None and "candidate_true=Some" in l:
                true_seen = t - t0
            elif ": candidate " in l and seen is None:
                seen = t - t0
            elif "pilot: dodge " in l:
                centre, accel = vec(l, "centre"), vec(l, "accel_ned")
                if centre is None or accel is None:
                    continue
                frame = i > 0 and "straight back" in lines[i - 1]
                dodges.append(
                    f"+{t - t0:.2f} s push ({', '.join(f'{a:.1f}' for a in accel)}) m/s^2,"
                    f" across the arrival {across(accel, centre, FALL_RATIO):.1f}, across_los {across(accel, centre, 0.0):.1f}"
                    + (", straight back out of a hole" if frame else "")
                )
        fmt = lambda s: "never" if s is None else f"+{s:.2f} s"
        print(f"  thrown at {t0:.2f} s: true flow's candidate {fmt(true_seen)}, detector's candidate {fmt(seen)}")
        for d in dodges or ["no dodge"]:
            print(f"    {d}")
    print(f"  {outcome}")
    hit = hit_by_throw(lines, outcome)
    if hit:
        print(f"  hit {hit[0]:.2f} s after the throw at {hit[1]:.2f} s, {hit[2]:.2f} m from its launch point (horizontally)")


def hit_by_throw(lines, outcome):
    """For a collision with a thrown object: (seconds from the last throw before it to the hit,
    that throw's time, horizontal distance from its launch point to the point of the hit)."""
    m = re.search(r'"with":"dynamic".*"at":\[(-?[0-9.e-]+),(-?[0-9.e-]+),', outcome)
    end = next((float(t.group(1)) for t in map(re.compile(r"^time: ([0-9.]+) s").match, reversed(lines)) if t), None)
    if m is None or end is None:
        return None
    launches = [(num(l, "t"), num(l, "x"), num(l, "y")) for l in lines if ": thrown " in l]
    launches = [th for th in launches if None not in th and th[0] <= end]
    if not launches:
        return None
    t0, x, y = max(launches)
    return end - t0, t0, math.hypot(float(m.group(1)) - x, float(m.group(2)) - y)


def main():
    if sys.argv[1:] in (["-h"], ["--help"]):
        print(__doc__)
        return
    if len(sys.argv) > 1:
        for path in sys.argv[1:]:
            try:
                with open(path) as f:
                    summarise(path, f.readlines())
            except OSError as e:
                sys.exit(f"cannot read {path}: {e.strerror}")
    else:
        summarise("stdin", sys.stdin.readlines())


if __name__ == "__main__":
    main()
