#!/usr/bin/env python3
"""How often a motion-head model sees a moving object, by the object's size.

    .venv-train/bin/python scripts/train/motion_by_size.py MODEL DATA [--gate 0.98] [--split val] [--limit 150] [--scale 1]

For each pair of the split (the first LIMIT) whose moving.png marks 25 or more pixels, it runs the
model (ONNX Runtime, frames as eval_onnx.py feeds them: value/255, cropped to the model's size
multiple) and counts the object's pixels whose probability of independent motion
(sigmoid of the fifth channel, `moving_logit`) is at least GATE. Per size class of the object
(pixels at the data's resolution) it prints the pairs, those with 25 or more pixels over the gate
(as `eval_onnx.py --motion-gates` counts a pair as seen) and the mean share of the object's
pixels over it. With --scale S the frames (bilinear) and the mask (nearest) are first enlarged S
times, as a camera with S times the resolution would see the same scene; the size classes stay
those of the data's resolution and a pair counts as seen with 25 S^2 pixels over the gate (the
same share of the image). Needs numpy, pillow and onnxruntime.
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
    a.add_argument("--scale", type=int, default=1, help="enlarge frames and mask this many times (1, 2, ...)")
    args = a.parse_args(argv)
    if not 0.0 < args.gate < 1.0:
        a.error(f"--gate {args.gate} must be between 0 and 1")
    if args.scale < 1:
        a.error(f"--scale {args.scale} must be 1 or more")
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
        size = int(mask.sum())
        if args.scale > 1:
            frames, mask = enlarge(frames, mask, args.scale)
        h, w = frames.shape[1] // mult * mult, frames.shape[2] // mult * mult
        y = sess.run(None, {"frames": frames[None, :, :h, :w].astype(np.float32) / 255.0})[0][0]
        prob = 1.0 / (1.0 + np.exp(-y[4]))
        m = mask[:h, :w]
        rows.append((size, int(m.sum()), int((prob[m] >= args.gate).sum())))
    scale = f", frames enlarged {args.scale} times" if args.scale > 1 else ""
    print(f"{args.model} on {args.data} ({args.split}, first {args.limit} pairs{scale}), gate {args.gate}:")
    for lo, hi in SIZES:
        r = [(n, k) for size, n, k in rows if size >= lo and (hi is None or size < hi)]
        if r:
            name = f"{lo}-{hi} px" if hi else f"{lo}+ px"
            seen = sum(1 for _, k in r if k >= 25 * args.scale**2)
            print(f"  object {name}: {len(r)} pairs, seen in {seen}, mean share of its pixels over the gate {np.mean([k / n for n, k in r]):.2f}")


def enlarge(frames, mask, scale):
    """Frames (C x H x W, uint8) enlarged `scale` times bilinearly, the mask (H x W, bool) by
    nearest neighbour."""
    from PIL import Image

    h, w = mask.shape
    size = (w * scale, h * scale)
    big = np.stack([np.asarray(Image.fromarray(c).resize(size, Image.BILINEAR)) for c in frames])
    return big, np.repeat(np.repeat(mask, scale, axis=0), scale, axis=1)


if __name__ == "__main__":
    main()
