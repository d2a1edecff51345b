"""Reading `minnav bench --json` reports, for scripts/bench-diff.py and scripts/bench-merge.py."""
import json
import sys


def load(path):
    """The report at `path`; exits naming the file where it cannot be read or is not a report."""
    try:
        with open(path) as f:
            report = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        sys.exit(f"{path}: {e} (give files written by `minnav bench --json`)")
    if not isinstance(report, dict) or "runs" not in report or "methods" not in report:
        sys.exit(f"{path}: no `runs` or `methods`: not a `minnav bench --json` report")
    return report
