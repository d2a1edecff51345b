#!/usr/bin/env python3
"""How often a motion-head model sees a moving object, by the object's size.

    .venv-train/bin/python scripts/train/motion_by_size.py MODEL DATA [--gate 0.98] [--split val] [--limit 150]

For each pair of the split (the first LIMIT) whose moving.png marks 25 or more pixels, it runs the
model (ONNX Runtime, frames as eval_onnx.py feeds them: value/255, cropped to the model's size
multiple) and counts the object's pixels whose probability of independent motion
(sigmoid of the fifth channel, `moving_logit`) is at least GATE. Per size class of the object
(pixels at the data's resolution) it prints the pairs, those with 25 or more pixels over the gate
(as `eval_onnx.py --motion-gates` counts a pair as seen) and the mean share of the object's
pixels over it. Needs numpy, pillow and onnxruntime.
"""
import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from data import DataError, load_split  # noqa: E402
from eval_onnx import open_model  # noqa: E402

SIZES = ((25, 100), (100, 400), (400, 1500), (1500, None))


def main(argv=None):
    a = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("model")
    a.add_argument("data")
    a.add_argument("--gate", type=float, default=0.98, help="probability a pixel must reach")
    a.add_argument("--split", default="val")
    a.add_argument("--limit", type=int, default=150, help="first this many pairs of the split")
    a.add_argument("--threads", type=int, default=1)
    args = a.parse_args(argv)
    if not 0.0 < args.gate < 1.0:
        a.error(f"--gate {args.gate} must be between 0 and 1")
    sess, meta = open_model(args.model, args.threads)
    if "moving_logit" not in meta.get("minnav.output_layout", ""):
        sys.exit(f"error: {args.model} has no motion head (no moving_logit in minnav.output_layout)")
    mult = int(meta.get("minnav.size_multiple", "16"))
    try:
        pairs = load_split(args.data, args.split, args.limit, log=None)
    except DataError as e:
        sys.exit(f"error: {e}")
    rows = []
    for frames, _, entry in pairs:
        mask = entry["moving"]
        if mask is None or mask.sum() < 25:
            continue
        h, w = frames.shape[1] // mult * mult, frames.shape[2] // mult * mult
        y = sess.run(None, {"frames": frames[None, :, :h, :w].astype(np.float32) / 255.0})[0][0]
        prob = 1.0 / (1.0 + np.exp(-y[4]))
        m = mask[:h, :w]
        rows.append((int(m.sum()), int((prob[m] >= args.gate).sum())))
    print(f"{args.model} on {args.data} ({args.split}, first {args.limit} pairs), gate {args.gate}:")
    for lo, hi in SIZES:
        r = [(n, k) for n, k in rows if n >= lo and (hi is None or n < hi)]
        if r:
            name = f"{lo}-{hi} px" if hi else f"{lo}+ px"
            seen = sum(1 for _, k in r if k >= 25)
            print(f"  object {name}: {len(r)} pairs, seen in {seen}, mean share of its pixels over the gate {np.mean([k / n for n, k in r]):.2f}")


if __name__ == "__main__":
    main()
