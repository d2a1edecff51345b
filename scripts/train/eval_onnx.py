"""Scores an exported model with ONNX Runtime on one split of a `minnav gen-data` folder.

    .venv-train/bin/python scripts/train/eval_onnx.py models/minnav_flow.onnx data/mixed256 --split test

Reports EPE (mean end-point error over pixels with known flow), Fl-all (share of pixels with error
> 3 px and > 5 % of the true magnitude, KITTI) and Spearman's rank correlation between the
predicted sigma (sqrt(sigma_x^2 + sigma_y^2)) and the actual end-point error, pooled over all
pixels of the split (a random subsample of 200 000 pixels when there are more). Frames are fed
as the model's metadata says (gray/255, replicated to 6 channels), cropped to the size multiple.
Where the pairs have moving.png, it also reports the EPE on the pixels of objects that move on
their own, and in how many pairs their median sigma is above the 99th percentile of the other
pixels' (what the closed loop's detector needs to see a thrown object). `--sigma-gates T1,T2,..`
adds, for each gate T (pixels, on the larger of sigma_x and sigma_y, as the detector reads it),
in how many pairs 25 or more pixels away from any moving object (6 px or more) are above T, and
in how many pairs with a moving object 25 or more of its pixels are (an upper bound on what
`detector.min_sigma_alone_px` would see: the detector needs 25 connected pixels, its smallest
blob at 256x192, inside its border). `--motion-gates P1,P2,..` does the same for a model with a
motion head (`moving_logit` in its output layout) on its probability of independent motion
(what `detector.min_moving_prob` reads), with its pixel precision and recall at each gate. Needs
numpy, pillow and onnxruntime only.
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from data import DataError, load_split  # noqa: E402


# Pairs whose moving objects cover fewer known pixels than this are left out of the moving-object
# figures (a median over a handful of pixels says little).
MIN_MOVING_PX = 20
# --sigma-gates: pixels above a gate that make a pair count, and how far from a moving object a
# pixel must be to count as static.
GATE_PX, GATE_AWAY_PX = 25, 6


def dilate(mask, r):
    """A boolean mask grown by r pixels (a square), without wrapping at the edges."""
    h, w = mask.shape
    p = np.pad(mask, r)
    out = np.zeros_like(mask)
    for dy in range(2 * r + 1):
        for dx in range(2 * r + 1):
            out |= p[dy : dy + h, dx : dx + w]
    return out


def rankdata(a):
    order = np.argsort(a, kind="mergesort")
    r = np.empty(len(a), np.float64)
    r[order] = np.arange(len(a), dtype=np.float64)
    # average ranks of ties
    s = a[order]
    bounds = np.flatnonzero(np.diff(s)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [len(a)]])
    for st, en in zip(starts, ends):
        if en - st > 1:
            r[order[st:en]] = (st + en - 1) / 2.0
    return r


def spearman(a, b):
    ra, rb = rankdata(a), rankdata(b)
    ra -= ra.mean()
    rb -= rb.mean()
    return float((ra * rb).sum() / np.sqrt((ra * ra).sum() * (rb * rb).sum()))


def open_model(path, threads):
    """An ONNX Runtime CPU session of the model at `path` and its metadata; a clear exit if it
    cannot be loaded."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    try:
        sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    except Exception as e:  # ONNX Runtime raises several kinds for unreadable models
        sys.exit(f"error: cannot load {path}: {e}")
    return sess, sess.get_modelmeta().custom_metadata_map


def main():
    a = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("model")
    a.add_argument("data")
    a.add_argument("--split", default="test", help="train, val, test, or all (every pair of the manifest)")
    a.add_argument("--limit", type=int, default=None, help="first N pairs of the split")
    a.add_argument("--threads", type=int, default=1)
    a.add_argument("--sigma-gates", default="", help="comma-separated sigma gates in pixels, e.g. 2.5,4,6 (see above)")
    a.add_argument("--motion-gates", default="", help="comma-separated probabilities for the motion head, e.g. 0.5,0.8 (see above)")
    args = a.parse_args()
    try:
        gates = [float(g) for g in args.sigma_gates.split(",") if g.strip()]
    except ValueError:
        a.error(f"--sigma-gates {args.sigma_gates!r}: give numbers separated by commas, e.g. 2.5,4,6")
    try:
        pgates = [float(g) for g in args.motion_gates.split(",") if g.strip()]
    except ValueError:
        a.error(f"--motion-gates {args.motion_gates!r}: give probabilities separated by commas, e.g. 0.5,0.8")
    if any(not 0.0 < g < 1.0 for g in pgates):
        a.error(f"--motion-gates {args.motion_gates!r}: each must lie strictly between 0 and 1")
    sess, meta = open_model(args.model, args.threads)
    layout = meta.get("minnav.output_layout")
    if layout not in ("flow_x,flow_y,log_sigma_x,log_sigma_y", "flow_x,flow_y,log_sigma_x,log_sigma_y,moving_logit"):
        sys.exit(f"error: {args.model}: minnav.output_layout is {layout!r}, not a layout this script reads")
    if pgates and not layout.endswith(",moving_logit"):
        sys.exit(f"error: {args.model} has no motion head (its output layout is {layout!r}): drop --motion-gates")
    mult = int(meta.get("minnav.size_multiple", "16"))
    try:
        pairs = load_split(args.data, args.split, args.limit, log=None)
    except DataError as e:
        sys.exit(f"error: {e}")
    if not pairs:
        sys.exit(f"error: {args.data} has no {args.split} pairs")
    epe_sum, fl_sum, n_px = 0.0, 0, 0
    sig_all, err_all = [], []
    mov_epe, mov_zero, mov_px, mov_pairs, mov_above = 0.0, 0.0, 0, 0, 0
    mov_sigma, static_p99 = [], []
    gate_static, gate_moving = [0] * len(gates), [0] * len(gates)
    pg_static, pg_moving, pg_tp, pg_fp, pg_fn = ([0] * len(pgates) for _ in range(5))
    n_marked = 0
    for frames, flow, entry in pairs:
        h, w = frames.shape[1:]
        h, w = h - h % mult, w - w % mult
        x = frames[None, :, :h, :w].astype(np.float32) / 255.0
        q = flow[:, :h, :w]
        out = sess.run(None, {"frames": x})[0][0]
        ok = (np.abs(q) < 1e9).all(axis=0) & np.isfinite(q).all(axis=0)
        e = np.linalg.norm(out[:2] - np.where(ok, q, 0), axis=0)
        mag = np.linalg.norm(np.where(ok, q, 0), axis=0)
        sigma = np.sqrt(np.exp(2 * out[2]) + np.exp(2 * out[3]))
        epe_sum += float(e[ok].sum())
        fl_sum += int(((e > 3.0) & (e > 0.05 * mag))[ok].sum())
        n_px += int(ok.sum())
        sig_all.append(sigma[ok])
        err_all.append(e[ok])
        mv = entry.get("moving")
        if gates:
            smax = np.exp(out[2:4]).max(axis=0)
            marked = np.zeros((h, w), bool) if mv is None else mv[:h, :w]
            on = marked & ok
            away = ok & ~dilate(marked, GATE_AWAY_PX)
            for j, g in enumerate(gates):
                gate_static[j] += int((smax[away] > g).sum() >= GATE_PX)
                gate_moving[j] += int(on.sum() >= MIN_MOVING_PX and (smax[on] > g).sum() >= GATE_PX)
        if pgates:
            prob = 1.0 / (1.0 + np.exp(-out[4]))
            marked = np.zeros((h, w), bool) if mv is None else mv[:h, :w]
            away = ~dilate(marked, GATE_AWAY_PX)
            n_marked += int(marked.sum() >= MIN_MOVING_PX)
            for j, g in enumerate(pgates):
                hot = prob >= g
                pg_static[j] += int(hot[away].sum() >= GATE_PX)
                pg_moving[j] += int(marked.sum() >= MIN_MOVING_PX and hot[marked].sum() >= GATE_PX)
                pg_tp[j] += int((hot & marked).sum())
                pg_fp[j] += int((hot & ~marked).sum())
                pg_fn[j] += int((~hot & marked).sum())
        if mv is not None and (mv[:h, :w] & ok).sum() >= MIN_MOVING_PX:
            on = mv[:h, :w] & ok
            mov_epe += float(e[on].sum())
            mov_zero += float(mag[on].sum())
            mov_px += int(on.sum())
            mov_pairs += 1
            mov_sigma.append(float(np.median(sigma[on])))
            static_p99.append(float(np.percentile(sigma[ok & ~mv[:h, :w]], 99)))
            mov_above += int(mov_sigma[-1] > static_p99[-1])
    sig, err = np.concatenate(sig_all), np.concatenate(err_all)
    if len(sig) > 200_000:
        idx = np.random.default_rng(0).choice(len(sig), 200_000, replace=False)
        sig, err = sig[idx], err[idx]
    zero = float(np.mean(np.concatenate([np.linalg.norm(np.where((np.abs(f) < 1e9).all(0), f, 0), axis=0).ravel() for _, f, _ in pairs])))
    print(f"{args.model} on {args.data} {args.split}: {len(pairs)} pairs, {n_px} known pixels")
    print(f"  EPE {epe_sum / n_px:.4f} px   Fl-all {100.0 * fl_sum / n_px:.2f} %   Spearman(sigma, |error|) {spearman(sig, err):.3f}")
    print(f"  (zero-flow EPE on the same pairs: {zero:.4f} px)")
    if mov_pairs:
        print(
            f"  on objects that move on their own ({mov_pairs} pairs with {MIN_MOVING_PX} or more such pixels, {mov_px} pixels): "
            f"EPE {mov_epe / mov_px:.4f} px (zero flow {mov_zero / mov_px:.4f}); "
            f"median sigma above the other pixels' 99th percentile in {mov_above} of {mov_pairs} pairs "
            f"(medians over those pairs: {np.median(mov_sigma):.3f} px against {np.median(static_p99):.3f} px)"
        )
    for j, g in enumerate(gates):
        print(
            f"  sigma over {g:g} px on {GATE_PX}+ static pixels in {gate_static[j]} of {len(pairs)} pairs, "
            f"on {GATE_PX}+ moving-object pixels in {gate_moving[j]} of {mov_pairs} pairs"
        )
    for j, g in enumerate(pgates):
        print(
            f"  motion probability over {g:g} on {GATE_PX}+ static pixels in {pg_static[j]} of {len(pairs)} pairs, "
            f"on {GATE_PX}+ moving-object pixels in {pg_moving[j]} of {n_marked} pairs; pixel precision "
            f"{pg_tp[j] / max(pg_tp[j] + pg_fp[j], 1):.3f}, recall {pg_tp[j] / max(pg_tp[j] + pg_fn[j], 1):.3f}"
        )


if __name__ == "__main__":
    main()
