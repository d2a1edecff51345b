"""Middlebury-layout flow data with a JSON manifest, as written by `minnav gen-data`.

DIR/manifest.json lists the pairs, each with its `id` (the folder DIR/<id> holding frame1.png,
frame2.png and flow.flo), its `generator` and its `split` (train, val or test). The manifest is
either a list of such entries or an object holding it under "pairs".

Frames are read as 8-bit; grayscale frames are replicated to three channels, so a pair becomes
6 channels (frame1 then frame2), each value / 255. Flow is frame1 -> frame2 in pixels; values
over 1e9 mark unknown flow (kept as they are and masked by the loss).

Training batches are drawn deterministically: sample order is a permutation per epoch seeded by
(seed, epoch), crops and flips come from a generator seeded by (seed, step), so a resumed run
sees exactly the batches an uninterrupted one would. Training flow over `max_flow` pixels in
magnitude is treated as unknown (the 3-D generator has rare pairs of hundreds of pixels).
"""

import json
import os
import sys

import numpy as np
from PIL import Image

FLO_MAGIC = 202021.25
MAX_FLO_SIDE = 1 << 15


class DataError(Exception):
    pass


def read_flo(path):
    """Middlebury .flo -> H x W x 2 float32."""
    with open(path, "rb") as f:
        raw = f.read()
    if len(raw) < 12:
        raise DataError(f"{path}: {len(raw)} bytes, too short for a .flo header (12 bytes)")
    magic = np.frombuffer(raw, "<f4", 1, 0)[0]
    if magic != np.float32(FLO_MAGIC):
        raise DataError(f"{path}: magic {magic} is not {FLO_MAGIC}: not a Middlebury .flo file")
    w, h = (int(v) for v in np.frombuffer(raw, "<i4", 2, 4))
    if not (0 < w <= MAX_FLO_SIDE and 0 < h <= MAX_FLO_SIDE):
        raise DataError(f"{path}: size {w}x{h} is out of range (1..{MAX_FLO_SIDE})")
    need = 12 + 8 * w * h
    if len(raw) != need:
        raise DataError(f"{path}: {len(raw)} bytes, a {w}x{h} .flo needs {need}: truncated or corrupt")
    return np.frombuffer(raw, "<f4", 2 * w * h, 12).reshape(h, w, 2).copy()


def write_flo(path, flow):
    h, w, _ = flow.shape
    with open(path, "wb") as f:
        f.write(np.array([FLO_MAGIC], "<f4").tobytes())
        f.write(np.array([w, h], "<i4").tobytes())
        f.write(np.ascontiguousarray(flow, "<f4").tobytes())


def read_frame(path):
    """PNG -> H x W x 3 uint8 (grayscale replicated)."""
    try:
        im = Image.open(path)
        im.load()
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: cannot read image: {e}") from e
    if im.mode in ("L", "I;16", "I", "F"):
        a = np.asarray(im.convert("L"))
        return np.repeat(a[:, :, None], 3, axis=2)
    return np.asarray(im.convert("RGB"))


def load_manifest(root):
    path = os.path.join(root, "manifest.json")
    if not os.path.exists(path):
        raise DataError(f"{path} not found: point --data at a folder written by `minnav gen-data`")
    with open(path) as f:
        try:
            m = json.load(f)
        except json.JSONDecodeError as e:
            raise DataError(f"{path}: not valid JSON: {e}") from e
    pairs = m.get("pairs") if isinstance(m, dict) else m
    if not isinstance(pairs, list):
        raise DataError(f"{path}: expected a list of pairs or an object with a \"pairs\" list")
    for i, p in enumerate(pairs):
        if not isinstance(p, dict) or "id" not in p or "split" not in p:
            raise DataError(f"{path}: entry {i} lacks \"id\" or \"split\"")
    return pairs


def load_split(root, split, limit=None, log=sys.stdout):
    """Decodes every pair of `split` into memory: list of (frames 6xHxW uint8, flow 2xHxW f32,
    entry). The entry is the manifest's, plus "moving": the HxW bool mask of moving.png, or None.
    `split` "all" takes every pair (a folder of held-out flights, say)."""
    pairs = [p for p in load_manifest(root) if split == "all" or p["split"] == split]
    if limit is not None:
        pairs = pairs[:limit]
    out = []
    for p in pairs:
        d = os.path.join(root, str(p["id"]))
        f1 = read_frame(os.path.join(d, "frame1.png"))
        f2 = read_frame(os.path.join(d, "frame2.png"))
        flo = read_flo(os.path.join(d, "flow.flo"))
        if f1.shape != f2.shape or f1.shape[:2] != flo.shape[:2]:
            raise DataError(
                f"{d}: frame1 {f1.shape[1]}x{f1.shape[0]}, frame2 {f2.shape[1]}x{f2.shape[0]} "
                f"and flow {flo.shape[1]}x{flo.shape[0]} differ in size"
            )
        frames = np.concatenate([f1, f2], axis=2).transpose(2, 0, 1).copy()
        # moving.png (pixels on an object that moves on its own) is optional: pairs written
        # before it existed, or by other tools, have none, and count as having no such pixels.
        mov_path = os.path.join(d, "moving.png")
        moving = None
        if os.path.exists(mov_path):
            moving = read_frame(mov_path)[:, :, 0] > 127
            if moving.shape != f1.shape[:2]:
                raise DataError(f"{mov_path} is {moving.shape[1]}x{moving.shape[0]} but the frames are {f1.shape[1]}x{f1.shape[0]}")
        out.append((frames, flo.transpose(2, 0, 1).copy(), dict(p, moving=moving)))
    if log is not None:
        print(f"loaded {len(out)} {split} pairs from {root}", file=log, flush=True)
    return out


class BatchSampler:
    """Deterministic random crops and flips from an in-memory split."""

    def __init__(self, samples, batch, crop_w, crop_h, seed, max_flow=None):
        fits = [s for s in samples if s[0].shape[1] >= crop_h and s[0].shape[2] >= crop_w]
        if not fits:
            raise DataError(
                f"no training pair is at least {crop_w}x{crop_h}: lower --width/--height or "
                f"generate larger pairs"
            )
        self.samples = fits
        self.skipped = len(samples) - len(fits)
        self.batch, self.crop_w, self.crop_h, self.seed = batch, crop_w, crop_h, seed
        self.max_flow = max_flow
        self._perm_epoch, self._perm = None, None

    def _index(self, g):
        n = len(self.samples)
        epoch, pos = divmod(g, n)
        if epoch != self._perm_epoch:
            self._perm = np.random.default_rng([self.seed, 1, epoch]).permutation(n)
            self._perm_epoch = epoch
        return int(self._perm[pos])

    def batch_at(self, step, with_moving=False):
        """Frames N x 6 x h x w float32 in 0..1 and flow N x 2 x h x w for training step `step`;
        `with_moving`: also the moving-object masks, N x 1 x h x w float32 (0 or 1)."""
        rng = np.random.default_rng([self.seed, 2, step])
        xs, ys, ms = [], [], []
        for i in range(self.batch):
            frames, flow, entry = self.samples[self._index(step * self.batch + i)]
            h, w = frames.shape[1:]
            y0 = int(rng.integers(0, h - self.crop_h + 1))
            x0 = int(rng.integers(0, w - self.crop_w + 1))
            fr = frames[:, y0 : y0 + self.crop_h, x0 : x0 + self.crop_w]
            fl = flow[:, y0 : y0 + self.crop_h, x0 : x0 + self.crop_w].copy()
            mov = entry.get("moving")
            mv = np.zeros((self.crop_h, self.crop_w), bool) if mov is None else mov[y0 : y0 + self.crop_h, x0 : x0 + self.crop_w]
            if rng.random() < 0.5:  # left-right: x reverses, so does flow_x
                fr = fr[:, :, ::-1]
                fl = fl[:, :, ::-1]
                fl[0] = np.where(np.abs(fl[0]) < 1e9, -fl[0], fl[0])
                mv = mv[:, ::-1]
            if rng.random() < 0.5:  # up-down: flow_y changes sign
                fr = fr[:, ::-1, :]
                fl = fl[:, ::-1, :]
                fl[1] = np.where(np.abs(fl[1]) < 1e9, -fl[1], fl[1])
                mv = mv[::-1, :]
            ms.append(np.ascontiguousarray(mv, np.float32)[None])
            if self.max_flow is not None:
                # implausibly large flow (a surface right in front of the camera) is left out
                # of training, as unknown flow is
                big = np.hypot(np.where(np.abs(fl[0]) < 1e9, fl[0], 0), np.where(np.abs(fl[1]) < 1e9, fl[1], 0)) > self.max_flow
                fl[:, big] = 1e10
            xs.append(np.ascontiguousarray(fr, np.float32) / 255.0)
            ys.append(np.ascontiguousarray(fl, np.float32))
        if with_moving:
            return np.stack(xs), np.stack(ys), np.stack(ms)
        return np.stack(xs), np.stack(ys)


def crop_to_multiple(frames, flow, multiple):
    """Top-left crop of one pair to the largest multiple of `multiple` in each dimension."""
    h, w = frames.shape[1:]
    hh, ww = h - h % multiple, w - w % multiple
    if hh == 0 or ww == 0:
        raise DataError(f"pair of {w}x{h} is smaller than the network's size multiple {multiple}")
    return frames[:, :hh, :ww], flow[:, :hh, :ww]
