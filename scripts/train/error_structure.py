"""How the flow network's error is shaped: against image texture, flow size, and in space.

    .venv-train/bin/python scripts/train/error_structure.py models/minnav_flow.onnx data/creep160eval --pairs 60

For the first PAIRS pair folders (frame1.png, frame2.png, flow.flo) of a `minnav gen-data` folder
it prints, over pixels with known flow:
- by texture (the smaller eigenvalue of the image's 5 x 5 structure tensor, in sixths of its
  range): median error, mean error and median predicted sigma;
- by true flow length: the median gain (estimate projected on the truth, over the truth's length)
  and median error, which show a bias toward zero if there is one;
- the correlation of the x error with itself 1, 2, 4 and 8 px to the right: how far one error
  reaches. Errors that reach far do not average out over neighbouring pixels, nor over frames of
  a scene that barely moves.
Frames are padded (edge) to a multiple of 32, as `flow::onnx` pads them. Needs numpy, pillow and
onnxruntime only.
"""

import argparse
import glob
import os
import sys

import numpy as np
import onnxruntime as ort

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from data import DataError, read_flo, read_frame  # noqa: E402


def box_sum(a, r):
    k = 2 * r + 1
    c = np.cumsum(np.cumsum(np.pad(a, ((r + 1, r), (r + 1, r)), mode="edge"), 0), 1)
    return c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("model")
    ap.add_argument("data")
    ap.add_argument("--pairs", type=int, default=60)
    a = ap.parse_args()
    dirs = sorted(d for d in glob.glob(os.path.join(a.data, "*", "")) if os.path.exists(os.path.join(d, "flow.flo")))[: a.pairs]
    if not dirs:
        raise SystemExit(f"{a.data}: no pair folders (frame1.png, frame2.png, flow.flo). Fix: make some with `minnav gen-data`")
    sess = ort.InferenceSession(a.model, providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    tex, err, sig, mag, gain = [], [], [], [], []
    corr = {lag: [] for lag in (1, 2, 4, 8)}
    for d in dirs:
        try:
            f1, f2 = (read_frame(d + n)[..., 0].astype(np.float32) for n in ("frame1.png", "frame2.png"))
            gt = read_flo(d + "flow.flo")
        except DataError as e:
            raise SystemExit(str(e))
        h, w = f1.shape
        pad = ((0, (-h) % 32), (0, (-w) % 32))
        x = np.concatenate([np.repeat(np.pad(f, pad, mode="edge")[None], 3, 0) for f in (f1, f2)])[None] / 255.0
        o = sess.run(None, {name: x.astype(np.float32)})[0][0][:, :h, :w]
        known = np.abs(gt).max(-1) < 1e9
        e = np.hypot(o[0] - gt[..., 0], o[1] - gt[..., 1])
        gy, gx = np.gradient(f1 / 255.0)
        sa, sb, sc = box_sum(gx * gx, 2), box_sum(gx * gy, 2), box_sum(gy * gy, 2)
        lmin = (sa + sc) / 2 - np.sqrt(((sa - sc) / 2) ** 2 + sb**2)
        m2 = gt[..., 0] ** 2 + gt[..., 1] ** 2
        tex.append(lmin[known])
        err.append(e[known])
        sig.append(np.maximum(np.exp(o[2]), np.exp(o[3]))[known])
        mag.append(np.sqrt(m2)[known])
        gain.append(((o[0] * gt[..., 0] + o[1] * gt[..., 1]) / np.maximum(m2, 1e-6))[known])
        if known.all():
            ex = o[0] - gt[..., 0]
            ex = ex - ex.mean()
            for lag in corr:
                corr[lag].append((ex[:, lag:] * ex[:, :-lag]).mean() / max((ex * ex).mean(), 1e-12))
    tex, err, sig, mag, gain = (np.concatenate(v) for v in (tex, err, sig, mag, gain))
    print(f"{len(dirs)} pairs, {len(err)} pixels with known flow")
    print("by texture (structure tensor's smaller eigenvalue):")
    q = np.quantile(tex, np.linspace(0, 1, 7))
    for lo, hi in zip(q[:-1], q[1:]):
        m = (tex >= lo) & (tex <= hi)
        print(f"  {lo:.2e} to {hi:.2e}: error median {np.median(err[m]):.3f} mean {err[m].mean():.3f} px, sigma median {np.median(sig[m]):.3f} px")
    print("by true flow length:")
    q = np.quantile(mag, np.linspace(0, 1, 7))
    for lo, hi in zip(q[:-1], q[1:]):
        m = (mag >= lo) & (mag <= hi)
        print(f"  {lo:.2f} to {hi:.2f} px: gain median {np.median(gain[m]):.3f}, error median {np.median(err[m]):.3f} px")
    print("x error's correlation with itself, pairs with flow known everywhere:")
    for lag, v in corr.items():
        print(f"  {lag} px: {np.mean(v):.2f}" if v else f"  {lag} px: no pair")


if __name__ == "__main__":
    main()
