#!/usr/bin/env python3
"""Two `minnav bench --json` reports flight by flight.

Usage: scripts/bench-diff.py BEFORE.json AFTER.json [AFTER.json ...]
(a git revision works too: git show REV:docs/bench.json > before.json). Several AFTER reports
are taken together, as the parts scripts/bench-seeds.sh leaves (a flight in two is refused).

Per method in both: successes before and after, flights that are the same (outcome, motif,
dodges and flight time to 0.01 s), and each seed whose outcome changed.
"""
import collections
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_report import load  # noqa: E402


def runs(*paths):
    out = {}
    for path in paths:
        for r in load(path)["runs"]:
            key = (r["method"], r["scenario"])
            if key in out:
                sys.exit(f"{path}: {key[0]} on {key[1]} is in another report too: give each flight once")
            out[key] = r
    return out


def outcome(r):
    o = r["outcome"]
    return o["outcome"] + (f" ({o['motif']})" if "motif" in o else "")


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    before, after = runs(sys.argv[1]), runs(*sys.argv[2:])
    methods = sorted({m for m, _ in before} & {m for m, _ in after})
    if not methods:
        sys.exit("the two reports have no method in common")
    for m in methods:
        keys = sorted(k for k in before if k[0] == m and k in after)
        same, changed = 0, []
        for k in keys:
            a, b = before[k], after[k]
            if (outcome(a), a["dodges"], round(a["time_s"], 2)) == (outcome(b), b["dodges"], round(b["time_s"], 2)):
                same += 1
            if outcome(a) != outcome(b):
                changed.append(f"{k[1]}: {outcome(a)} -> {outcome(b)}")
        ok = lambda d: sum(1 for k in keys if d[k]["outcome"]["outcome"] == "success")
        fails = lambda d: collections.Counter(outcome(d[k]) for k in keys if d[k]["outcome"]["outcome"] != "success")
        print(f"{m}: {len(keys)} flights in both; successes {ok(before)} -> {ok(after)}; "
              f"the same flight {same} of {len(keys)}; dodges {sum(before[k]['dodges'] for k in keys)} -> {sum(after[k]['dodges'] for k in keys)}")
        print(f"  failures before: {dict(sorted(fails(before).items()))}")
        print(f"  failures after:  {dict(sorted(fails(after).items()))}")
        for c in changed:
            print(f"  {c}")


if __name__ == "__main__":
    main()
