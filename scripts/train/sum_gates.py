"""Sums eval_onnx.py's per-gate pair counts over several of its outputs (one per flight, say).

    .venv-train/bin/python scripts/train/sum_gates.py models/train/RUN/per-pair/stepN-held-s10*.txt

For each motion gate (`--motion-gates`) and each sigma gate (`--sigma-gates`) found in the files:
in how many pairs 25 or more static pixels are over it, of how many pairs, and in how many
pairs 25 or more of a moving object's pixels are, of how many pairs with such an object. A gate
missing from some of the files is an error (the sums would not be over the same pairs).
"""

import collections
import re
import sys

LINE = re.compile(
    r"(motion probability|sigma) over ([0-9.]+)(?: px)? on 25\+ static pixels in (\d+) of (\d+) pairs, "
    r"on 25\+ moving-object pixels in (\d+) of (\d+) pairs"
)


def main(paths):
    if not paths:
        sys.exit("usage: sum_gates.py EVAL_OUTPUT.txt [...]  (the outputs of eval_onnx.py with --motion-gates or --sigma-gates)")
    sums = collections.OrderedDict()
    seen_in = collections.Counter()
    for path in paths:
        try:
            text = open(path).read()
        except OSError as e:
            sys.exit(f"error: cannot read {path}: {e.strerror}")
        found = set()
        for m in LINE.finditer(text):
            key = (m.group(1), m.group(2))
            if key in found:
                continue
            found.add(key)
            acc = sums.setdefault(key, [0, 0, 0, 0])
            for i in range(4):
                acc[i] += int(m.group(i + 3))
        if not found:
            sys.exit(f"error: {path} has no gate lines: give eval_onnx.py's output run with --motion-gates or --sigma-gates")
        seen_in.update(found)
    partial = [k for k in sums if seen_in[k] != len(paths)]
    if partial:
        names = ", ".join(f"{what} {gate}" for what, gate in partial)
        sys.exit(f"error: gates {names} are in only some of the {len(paths)} files: run eval_onnx.py with the same gates on each")
    print(f"{len(paths)} files")
    for (what, gate), (fs, n, mv, nm) in sums.items():
        print(f"{what} over {gate}: static in {fs} of {n} pairs, moving object in {mv} of {nm} pairs")


if __name__ == "__main__":
    main(sys.argv[1:])
