#!/usr/bin/env python3
"""Several `minnav bench --json` reports of one config, flown in parts, as one report.

Usage: scripts/bench-merge.py OUT.json IN.json [IN.json ...]

A long benchmark can be flown in parts (`minnav bench --seeds 0..20 ...`, then `20..40`, or one
method at a time): each flight depends only on its seed, method and config, so the parts together
are the flights one run over every seed would fly. This joins their runs, refuses a flight that
two parts both hold and parts that rendered a method at different sizes, and writes OUT.json
with each method's summary computed as `minnav bench` computes it (success rate, path length
increase over the depth baseline, failures by motif, mean compute, time and clearance). It
prints the markdown table `minnav bench` prints. The parts must come from the same config and
build: that is not in the reports, so it is the caller's to keep.
"""
import collections
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_report import load  # noqa: E402


def failed_motif(o):
    """As `Outcome::failed_motif` in src/sim/runner.rs."""
    kind = o["outcome"]
    if kind == "success":
        return None
    if kind == "collision":
        return o.get("motif") or o["with"].lower()
    if kind == "timeout":
        return o.get("motif") or "timeout"
    return "error"


def seed(r):
    return int(r["scenario"].rsplit("-", 1)[1])


def summary(name, mine, base_len, render_px):
    """As `run_suite` in src/bench.rs."""
    n = max(len(mine), 1)
    ok = [r for r in mine if r["outcome"]["outcome"] == "success"]
    fails = collections.Counter(failed_motif(r["outcome"]) for r in mine if r not in ok)
    incs = []
    if name != "depth-baseline":
        incs = [100.0 * (r["path_length_m"] - base_len[r["scenario"]]) / base_len[r["scenario"]] for r in ok if r["scenario"] in base_len]
    m = {"name": name}
    if render_px is not None:
        m["render_px"] = render_px
    m.update(
        {
            "runs": len(mine),
            "successes": len(ok),
            "success_rate": len(ok) / n,
            "path_length_increase_pct": sum(incs) / len(incs) if incs else None,
            "failures_by_motif": dict(sorted(fails.items())),
            "mean_compute_ms_per_frame": sum(r["compute_ms_per_frame"] for r in mine) / n,
            "mean_time_s": sum(r["time_s"] for r in mine) / n,
            "mean_min_clearance_m": sum(r["min_clearance_m"] for r in mine) / n,
        }
    )
    return m


def markdown(methods):
    """As `markdown` in src/bench.rs."""
    s = "| method | success rate % | path length increase % | failures by motif | compute ms/frame | mean time s | mean min clearance m |\n"
    s += "|---|---|---|---|---|---|---|\n"
    for m in methods:
        fails = ", ".join(f"{k}: {v}" for k, v in m["failures_by_motif"].items()) or "-"
        if m["name"] == "depth-baseline":
            inc = "(reference)"
        elif m["path_length_increase_pct"] is None:
            inc = "- (no common successes)"
        else:
            inc = f"{m['path_length_increase_pct']:.2f}"
        rate = f"{100.0 * m['success_rate']:.0f} ({m['successes']}/{m['runs']})"
        s += f"| {m['name']} | {rate} | {inc} | {fails} | {m['mean_compute_ms_per_frame']:.2f} | {m['mean_time_s']:.1f} | {m['mean_min_clearance_m']:.2f} |\n"
    return s


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__.strip())
    out, parts = sys.argv[1], sys.argv[2:]
    runs, render, order, wall = {}, {}, [], 0.0
    for path in parts:
        report = load(path)
        wall += report.get("wall_time_s", 0.0)
        for m in report["methods"]:
            # Reports before per-method sizes hold one size for every method.
            px = m.get("render_px", report.get("render_px"))
            if m["name"] in render and px is not None and render[m["name"]] not in (None, px):
                sys.exit(f"{path}: {m['name']} rendered at {px}, another part at {render[m['name']]}: not one config")
            if m["name"] not in render:
                order.append(m["name"])
            render[m["name"]] = render.get(m["name"]) or px
        for r in report["runs"]:
            key = (r["method"], r["scenario"])
            if key in runs:
                sys.exit(f"{path}: {r['method']} on {r['scenario']} is in two parts: give each flight once")
            runs[key] = r
    ordered = sorted(runs.values(), key=lambda r: (seed(r), order.index(r["method"])))
    base_len = {r["scenario"]: r["path_length_m"] for r in ordered if r["method"] == "depth-baseline" and r["outcome"]["outcome"] == "success"}
    methods = [summary(name, [r for r in ordered if r["method"] == name], base_len, render[name]) for name in order]
    seeds = sorted({seed(r) for r in ordered})
    missing = sorted(set(range(seeds[0], seeds[-1] + 1)) - set(seeds))
    if missing:
        sys.exit(f"seeds {missing} are in no part: the report would not cover {seeds[0]}..{seeds[-1] + 1}")
    for m in methods:
        if m["runs"] != len(seeds):
            sys.exit(f"{m['name']} flew {m['runs']} of the {len(seeds)} seeds: fly the rest before merging")
    report = {"seeds": [seeds[0], seeds[-1] + 1], "methods": methods, "wall_time_s": wall, "runs": ordered}
    with open(out, "w") as f:
        json.dump(report, f, indent=2)
        f.write("\n")
    print(markdown(methods), end="")
    print(f"wrote {out}: {len(ordered)} flights, seeds {seeds[0]}..{seeds[-1] + 1}, {wall:.0f} s of bench wall time summed over the parts")


if __name__ == "__main__":
    main()
