"""Smoke test of the training side; runs where torch is installed (scripts/train/setup.sh).

    .venv-train/bin/python scripts/train/test_smoke.py

Skips with a message (exit 0) where torch, onnx or onnxruntime is missing. Checks: both variants
build within the parameter limits and give five levels of the right shapes; the loss masks
unknown flow and is minimal where sigma^2 equals the error; a few Adam steps on one repeated batch
lower the loss; flips keep flow consistent with the frames; a .flo round-trips; train.py runs,
checkpoints and resumes to the same weights as an uninterrupted run on a tiny generated data set;
the export is opset 17 / IR 8 with the metadata and matches PyTorch in ONNX Runtime at two sizes.
"""

import json
import os
import shutil
import sys
import tempfile
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

try:
    import numpy as np
    import onnx  # noqa: F401
    import onnxruntime  # noqa: F401
    import torch
    from PIL import Image
except ImportError as e:  # pragma: no cover
    print(f"skipped: {e.name} is not installed; run scripts/train/setup.sh and use .venv-train/bin/python")
    sys.exit(0)

import data  # noqa: E402
import eval_onnx  # noqa: E402
import export  # noqa: E402
import fixture  # noqa: E402
import motion_by_size  # noqa: E402
import summary  # noqa: E402
import loss  # noqa: E402
import model  # noqa: E402
import train  # noqa: E402

torch.set_num_threads(1)


def shifted_pair(rng, w, h, dx, dy):
    """A textured frame and the same frame shifted by (dx, dy) whole pixels: frame1 -> frame2 flow
    is (dx, dy) where the source pixel is inside frame1, unknown (1e10) where it came from outside."""
    pad = max(abs(dx), abs(dy)) + 1
    base = rng.integers(0, 256, size=(h + 2 * pad, w + 2 * pad), dtype=np.uint8)
    f1 = base[pad : pad + h, pad : pad + w]
    f2 = base[pad - dy : pad - dy + h, pad - dx : pad - dx + w]
    flow = np.zeros((h, w, 2), np.float32)
    flow[..., 0], flow[..., 1] = dx, dy
    flow[:2, :2] = 1e10  # a patch of unknown flow
    return f1, f2, flow


def run_eval(*argv):
    """eval_onnx.py's printed report for these arguments."""
    import contextlib
    import io

    buf, saved = io.StringIO(), sys.argv
    sys.argv = ["eval_onnx.py", *argv]
    try:
        with contextlib.redirect_stdout(buf):
            eval_onnx.main()
    finally:
        sys.argv = saved
    return buf.getvalue()


def write_dataset(root, n_train=6, n_val=2, w=64, h=48, seed=0):
    rng = np.random.default_rng(seed)
    pairs = []
    for i in range(n_train + n_val):
        pid = f"{i:05d}"
        os.makedirs(os.path.join(root, pid))
        f1, f2, flow = shifted_pair(rng, w, h, int(rng.integers(-3, 4)), int(rng.integers(-3, 4)))
        Image.fromarray(f1).save(os.path.join(root, pid, "frame1.png"))
        Image.fromarray(f2).save(os.path.join(root, pid, "frame2.png"))
        data.write_flo(os.path.join(root, pid, "flow.flo"), flow)
        pairs.append({"id": pid, "generator": "shift", "split": "train" if i < n_train else "val"})
    with open(os.path.join(root, "manifest.json"), "w") as f:
        json.dump({"pairs": pairs}, f)


class Network(unittest.TestCase):
    def test_variants_within_limits(self):
        full = model.count_params(model.build("full"))
        half = model.count_params(model.build("half"))
        self.assertLessEqual(full, 2_800_000)
        self.assertGreater(full, 2_500_000)
        self.assertLess(half, 800_000)
        self.assertGreater(half, 600_000)

    def test_five_levels_coarse_to_fine(self):
        net = model.build("half").eval()
        with torch.no_grad():
            out = net(torch.rand(2, 6, 96, 128))
        self.assertEqual(len(out), model.LEVELS)
        for i, p in enumerate(out):
            f = 2 ** (model.LEVELS - 1 - i)
            self.assertEqual(tuple(p.shape), (2, 4, 96 // f, 128 // f))

    def test_levels_are_increments(self):
        # Zeroing the finest head makes the finest output exactly R(previous level).
        net = model.build("half").eval()
        with torch.no_grad():
            torch.nn.init.zeros_(net.head[-1].weight)
            torch.nn.init.zeros_(net.head[-1].bias)
            out = net(torch.rand(1, 6, 64, 64))
            expect = model.upsample_estimate(out[-2])
        self.assertTrue(torch.allclose(out[-1], expect, atol=1e-6))
        # and R doubles the flow channels, keeps the uncertainty channels
        p = torch.ones(1, 4, 4, 4)
        r = model.upsample_estimate(p)
        self.assertTrue(torch.allclose(r[:, :2], torch.full_like(r[:, :2], 2.0)))
        self.assertTrue(torch.allclose(r[:, 2:], torch.ones_like(r[:, 2:])))

    def test_the_warp_heads_residual_is_small_only_where_the_flow_is_right_and_it_exports(self):
        # frame2 is frame1 moved 2 px right: with that flow the residual vanishes inside the
        # frame, with none it does not; the warp head's model runs in ONNX Runtime as in torch.
        a = torch.rand(1, 1, 32, 48)
        x = torch.cat([a.repeat(1, 3, 1, 1), torch.roll(a, 2, dims=3).repeat(1, 3, 1, 1)], 1)
        flow = torch.zeros(1, 2, 32, 48)
        flow[:, 0] = 2.0
        self.assertLess(float(model.warp_residual(x, flow)[..., 4:-4].max()), 1e-4)
        self.assertGreater(float(model.warp_residual(x, torch.zeros_like(flow)).mean()), 0.1)
        torch.manual_seed(0)
        net = model.build("half", "warp").eval()
        with tempfile.TemporaryDirectory() as tmp:
            out = os.path.join(tmp, "warp.onnx")
            export.export(net, out, export.metadata("half", model.count_params(net), 0, "untrained", None, "warp"))
            self.assertLess(max(export.compare(net, out, [(64, 48)]).values()), 1e-4)
            y = onnxruntime.InferenceSession(out, providers=["CPUExecutionProvider"]).run(
                None, {"frames": np.random.rand(1, 6, 48, 64).astype(np.float32)}
            )[0]
        self.assertEqual(y.shape, (1, 5, 48, 64))

    def test_bad_size_is_a_clear_error(self):
        with self.assertRaisesRegex(ValueError, "multiple of 16"):
            model.build("half")(torch.rand(1, 6, 50, 64))
        with self.assertRaisesRegex(ValueError, "unknown variant"):
            model.build("quarter")


class Loss(unittest.TestCase):
    def test_unknown_flow_is_masked(self):
        flow = torch.zeros(1, 2, 16, 16)
        flow[:, :, :8] = 1e10
        pred = [torch.zeros(1, 4, 16, 16)]
        pred[0][:, :2, 8:] = 1.0  # error 1 only on known pixels
        total, _ = loss.multiscale_loss(pred, flow)
        s = torch.nn.functional.softplus(torch.tensor(0.0))
        self.assertAlmostEqual(float(total), float(1.0 / (s + model.SIGMA_EPS) + s), places=5)
        # the unknown half changes nothing whatever is predicted there
        pred[0][:, :2, :8] = 1e6
        self.assertAlmostEqual(float(loss.multiscale_loss(pred, flow)[0]), float(total), places=4)

    def test_weights_make_a_weighted_mean(self):
        # Error 1 on the left half, 3 on the right: weight 1 everywhere is the plain loss; weight
        # 4 on the right half moves the mean toward the right half's term by 4:1.
        flow = torch.zeros(1, 2, 16, 16)
        pred = torch.zeros(1, 4, 16, 16)
        pred[:, :2, :, :8], pred[:, :2, :, 8:] = 1.0, 3.0
        plain = float(loss.multiscale_loss([pred], flow)[0])
        ones = float(loss.multiscale_loss([pred], flow, torch.ones(1, 1, 16, 16))[0])
        self.assertAlmostEqual(ones, plain, places=5)
        w = torch.ones(1, 1, 16, 16)
        w[..., 8:] = 4.0
        s = float(torch.nn.functional.softplus(torch.tensor(0.0))) + model.SIGMA_EPS
        left, right = 1.0 / s + s - model.SIGMA_EPS, 3.0 / s + s - model.SIGMA_EPS
        self.assertAlmostEqual(float(loss.multiscale_loss([pred], flow, w)[0]), (left + 4 * right) / 5, places=4)
        # a coarser level's weight is the mean over its blocks: both levels see the same mean
        two = [torch.nn.functional.avg_pool2d(pred, 2) / torch.tensor([2.0, 2.0, 1.0, 1.0])[None, :, None, None], pred]
        total = float(loss.multiscale_loss(two, flow, w)[0])
        self.assertAlmostEqual(total, (0.5 / s + (1.5 / s) * 4 + 5 * (s - model.SIGMA_EPS)) / 5 + (left + 4 * right) / 5, places=4)

    def test_sigma_optimum_is_sqrt_error(self):
        flow = torch.zeros(1, 2, 4, 4)
        best_u, best = None, None
        for u in np.linspace(-3, 4, 701):
            p = torch.zeros(1, 4, 4, 4)
            p[:, :2] = 4.0  # |error| = 4 on both components
            p[:, 2:] = float(u)
            v = float(loss.multiscale_loss([p], flow)[0])
            if best is None or v < best:
                best, best_u = v, u
        sigma = float(torch.nn.functional.softplus(torch.tensor(best_u))) + model.SIGMA_EPS
        self.assertAlmostEqual(sigma, 2.0, delta=0.02)

    def test_moving_sigma_hinge_pushes_sigma_up_on_moving_pixels_only(self):
        flow = torch.zeros(1, 2, 4, 4)
        flow[0, :, 0, 0] = 2e9  # unknown flow: left out even where marked moving
        moving = torch.zeros(1, 1, 4, 4)
        moving[0, 0, :2] = 1.0  # the top two rows: 7 known moving pixels
        sigma_of = lambda u: float(torch.nn.functional.softplus(torch.tensor(u))) + model.SIGMA_EPS  # noqa: E731
        p = torch.zeros(1, 4, 4, 4)
        p[:, 2:] = -2.0  # sigma ~ 0.128 everywhere
        v = float(loss.moving_sigma_loss(p, moving, flow, 2.0))
        self.assertAlmostEqual(v, np.log(2.0) - np.log(sigma_of(-2.0)), places=5)
        # sigma above the target: no loss; the pixels not marked never count
        p[:, 2:, :2] = 5.0
        self.assertEqual(float(loss.moving_sigma_loss(p, moving, flow, 2.0)), 0.0)
        # half the moving pixels short: the mean over the marked known pixels
        p[:, 2:, 1] = -2.0
        v = float(loss.moving_sigma_loss(p, moving, flow, 2.0))
        self.assertAlmostEqual(v, (4 / 7) * (np.log(2.0) - np.log(sigma_of(-2.0))), places=5)
        # no moving pixel: zero, not NaN
        self.assertEqual(float(loss.moving_sigma_loss(p, torch.zeros_like(moving), flow, 2.0)), 0.0)

    def test_gt_downsampling_scales_flow(self):
        flow = torch.full((1, 2, 16, 16), 8.0)
        mask = loss.valid_mask(flow)
        q, m = loss.downsample_gt(flow, mask, 4)
        self.assertEqual(tuple(q.shape), (1, 2, 4, 4))
        self.assertTrue(torch.allclose(q, torch.full_like(q, 2.0)))
        self.assertTrue(bool((m == 1).all()))

    def test_training_steps_lower_the_loss(self):
        torch.manual_seed(0)
        net = model.build("half")
        rng = np.random.default_rng(0)
        xs, ys = [], []
        for _ in range(2):
            f1, f2, flow = shifted_pair(rng, 64, 48, 2, -1)
            fr = np.stack([f1, f1, f1, f2, f2, f2]).astype(np.float32) / 255.0
            xs.append(fr)
            ys.append(flow.transpose(2, 0, 1))
        x, q = torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys))
        opt = torch.optim.Adam(net.parameters(), lr=2e-4)
        first = None
        for _ in range(8):
            total, _ = loss.multiscale_loss(net(x), q)
            first = float(total.detach()) if first is None else first
            opt.zero_grad()
            total.backward()
            opt.step()
        with torch.no_grad():
            last = float(loss.multiscale_loss(net(x), q)[0])
        self.assertLess(last, 0.9 * first)


class Spearman(unittest.TestCase):
    def test_dilate_grows_a_mask_without_wrapping(self):
        m = np.zeros((5, 6), bool)
        m[0, 0] = True
        d = eval_onnx.dilate(m, 1)
        self.assertEqual(int(d.sum()), 4)
        self.assertTrue(d[:2, :2].all() and not d[-1, -1] and not d[0, -1])

    def test_rank_correlation(self):
        a = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
        self.assertAlmostEqual(eval_onnx.spearman(a, a ** 3), 1.0)
        self.assertAlmostEqual(eval_onnx.spearman(a, -a), -1.0)
        # ties get average ranks: ranks of b are 0.5, 0.5, 2, 3, 4
        b = np.array([1.0, 1.0, 2.0, 3.0, 4.0])
        rb = np.array([0.5, 0.5, 2, 3, 4])
        ra = np.arange(5.0)
        expect = np.corrcoef(ra, rb)[0, 1]
        self.assertAlmostEqual(eval_onnx.spearman(a, b), expect)


class SumGates(unittest.TestCase):
    def test_pair_counts_are_summed_per_gate_and_missing_gates_are_an_error(self):
        import contextlib
        import io

        import sum_gates

        line = "  motion probability over {g} on 25+ static pixels in {a} of {b} pairs, on 25+ moving-object pixels in {c} of {d} pairs; pixel precision 0.9, recall 0.8\n"
        with tempfile.TemporaryDirectory() as tmp:
            one, two, short = (os.path.join(tmp, n) for n in ("one.txt", "two.txt", "short.txt"))
            with open(one, "w") as f:
                f.write("header\n" + line.format(g=0.99, a=3, b=40, c=10, d=12) + line.format(g=0.998, a=1, b=40, c=9, d=12))
            with open(two, "w") as f:
                f.write(line.format(g=0.99, a=2, b=20, c=5, d=5) + line.format(g=0.998, a=0, b=20, c=5, d=5))
            with open(short, "w") as f:
                f.write(line.format(g=0.99, a=2, b=20, c=5, d=5))
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                sum_gates.main([one, two])
            self.assertIn("motion probability over 0.99: static in 5 of 60 pairs, moving object in 15 of 17 pairs", out.getvalue())
            self.assertIn("motion probability over 0.998: static in 1 of 60 pairs, moving object in 14 of 17 pairs", out.getvalue())
            with self.assertRaises(SystemExit) as e:
                sum_gates.main([one, short])
            self.assertIn("0.998", str(e.exception.code))


class Data(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.mkdtemp()

    def tearDown(self):
        shutil.rmtree(self.tmp)

    def test_flo_round_trip_and_bad_magic(self):
        flow = np.random.default_rng(1).normal(size=(5, 7, 2)).astype(np.float32)
        p = os.path.join(self.tmp, "a.flo")
        data.write_flo(p, flow)
        np.testing.assert_array_equal(data.read_flo(p), flow)
        with open(p, "r+b") as f:
            f.write(b"ABCD")
        with self.assertRaisesRegex(data.DataError, "magic"):
            data.read_flo(p)
        data.write_flo(p, flow)
        with open(p, "r+b") as f:
            f.truncate(40)
        with self.assertRaisesRegex(data.DataError, "truncated"):
            data.read_flo(p)

    def test_split_all_takes_every_pair_of_the_manifest(self):
        write_dataset(self.tmp, n_train=3, n_val=2)
        ids = lambda split: [p[2]["id"] for p in data.load_split(self.tmp, split, log=None)]
        self.assertEqual(len(ids("train")), 3)
        self.assertEqual(len(ids("val")), 2)
        self.assertEqual(sorted(ids("all")), sorted(ids("train") + ids("val")))

    def test_flips_keep_flow_consistent(self):
        # After any crop/flip, frame2 at (x + u, y + v) must equal frame1 at (x, y).
        write_dataset(self.tmp, n_train=4, n_val=1)
        train_set = data.load_split(self.tmp, "train", log=None)
        s = data.BatchSampler(train_set, 4, 48, 32, seed=3)
        flips = set()
        for step in range(6):
            x, q = s.batch_at(step)
            for i in range(len(x)):
                f1, f2, u, v = x[i, 0], x[i, 3], q[i, 0], q[i, 1]
                ok = np.abs(u) < 1e9
                ys, xs = np.nonzero(ok)
                tx, ty = xs + u[ok].astype(int), ys + v[ok].astype(int)
                inside = (tx >= 0) & (tx < 48) & (ty >= 0) & (ty < 32)
                np.testing.assert_array_equal(f2[ty[inside], tx[inside]], f1[ys[inside], xs[inside]])
                flips.add((bool(u[ok][0] < 0), bool(v[ok][0] < 0)))
        self.assertGreater(len(flips), 1)
        # deterministic: the same step gives the same batch
        a, _ = s.batch_at(4)
        b, _ = data.BatchSampler(train_set, 4, 48, 32, seed=3).batch_at(4)
        np.testing.assert_array_equal(a, b)

    def test_the_moving_mask_is_cropped_and_flipped_with_the_frames(self):
        # moving.png marks the pixels of frame1 brighter than 200: after any crop and flip the
        # mask must still mark exactly those pixels of the batch's frame1.
        write_dataset(self.tmp, n_train=4, n_val=1)
        for p in sorted(os.listdir(self.tmp)):
            d = os.path.join(self.tmp, p)
            if os.path.isdir(d):
                f1 = np.asarray(Image.open(os.path.join(d, "frame1.png")))
                Image.fromarray(np.where(f1 > 200, 255, 0).astype(np.uint8)).save(os.path.join(d, "moving.png"))
        train_set = data.load_split(self.tmp, "train", log=None)
        s = data.BatchSampler(train_set, 4, 48, 32, seed=3)
        for step in range(6):
            x, q, m = s.batch_at(step, with_moving=True)
            self.assertEqual(m.shape, (4, 1, 32, 48))
            np.testing.assert_array_equal(m[:, 0] > 0.5, x[:, 0] > 200 / 255.0 + 1e-6)
            x2, q2 = s.batch_at(step)
            np.testing.assert_array_equal(x, x2)
        # pairs without moving.png have an empty mask; a mask of the wrong size is refused
        os.remove(os.path.join(self.tmp, "00000", "moving.png"))
        self.assertIsNone(data.load_split(self.tmp, "train", log=None)[0][2]["moving"])
        Image.fromarray(np.zeros((8, 8), np.uint8)).save(os.path.join(self.tmp, "00001", "moving.png"))
        with self.assertRaisesRegex(data.DataError, "moving.png is 8x8 but the frames are 64x48"):
            data.load_split(self.tmp, "train", log=None)

    def test_max_flow_masks_large_flow(self):
        write_dataset(self.tmp, n_train=4, n_val=1)
        train_set = data.load_split(self.tmp, "train", log=None)
        big = max(np.hypot(f[0], f[1])[2:, 2:].max() for _, f, _ in train_set)
        self.assertGreater(big, 1.5)
        _, q = data.BatchSampler(train_set, 4, 64, 48, seed=0, max_flow=1.5).batch_at(0)
        known = (np.abs(q) < 1e9).all(axis=1)
        self.assertTrue((np.hypot(q[:, 0], q[:, 1])[known] <= 1.5).all())
        self.assertTrue((~known).sum() > 4 * 4)  # more than the 2x2 unknown patches

    def test_missing_manifest_is_a_clear_error(self):
        with self.assertRaisesRegex(data.DataError, "manifest.json not found"):
            data.load_split(self.tmp, "train")


class TrainAndExport(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.mkdtemp()
        self.data = os.path.join(self.tmp, "data")
        write_dataset(self.data)

    def tearDown(self):
        shutil.rmtree(self.tmp)

    def run_train(self, run, steps, resume=False, extra=()):
        argv = [
            "--data", self.data, "--variant", "half", "--width", "48", "--height", "32",
            "--batch", "2", "--steps", str(steps), "--log-every", "2", "--val-every", "2",
            "--run-dir", run,
        ]
        train.main(argv + (["--resume"] if resume else []) + list(extra))

    def test_the_moving_sigma_hinge_trains_only_where_objects_move(self):
        # Without moving.png the hinge has no pixels and changes nothing; with it, the weights
        # move away from the run without it. Negative values are refused.
        weights = lambda run: torch.load(os.path.join(run, "checkpoints", "last.pt"), weights_only=False)["model"]  # noqa: E731
        runs = {name: os.path.join(self.tmp, name) for name in ("plain", "hinge", "plain_m", "hinge_m")}
        self.run_train(runs["plain"], 2)
        self.run_train(runs["hinge"], 2, extra=["--moving-sigma-px", "50"])
        for k, v in weights(runs["plain"]).items():
            self.assertTrue(torch.equal(v, weights(runs["hinge"])[k]), k)
        for p in sorted(os.listdir(self.data)):
            d = os.path.join(self.data, p)
            if os.path.isdir(d):
                f1 = np.asarray(Image.open(os.path.join(d, "frame1.png")))
                Image.fromarray(np.where(f1 > 128, 255, 0).astype(np.uint8)).save(os.path.join(d, "moving.png"))
        self.run_train(runs["plain_m"], 2)
        self.run_train(runs["hinge_m"], 2, extra=["--moving-sigma-px", "50"])
        a, b = weights(runs["plain_m"]), weights(runs["hinge_m"])
        self.assertTrue(any(not torch.equal(a[k], b[k]) for k in a))
        with self.assertRaises(SystemExit):
            train.parse_args(["--data", self.data, "--run-dir", runs["plain"], "--moving-sigma-px", "-1"])

    def test_the_motion_head_trains_alone_and_exports_a_fifth_channel(self):
        # A plain model, exported; a --motion run from it on pairs marked as the 3-D generator's
        # with a moving square: the flow weights stay the model's, the export has a fifth
        # channel whose first four equal the plain model's output, and the evaluator's motion
        # gates read it.
        plain_run, motion_run = os.path.join(self.tmp, "plain"), os.path.join(self.tmp, "motion")
        self.run_train(plain_run, 2)
        plain = os.path.join(self.tmp, "plain.onnx")
        export.main(["--checkpoint", os.path.join(plain_run, "checkpoints", "best.pt"), "--out", plain])
        with self.assertRaises(SystemExit):  # the shift pairs are no 3-D pairs: nothing to learn from
            self.run_train(motion_run, 4, extra=["--motion", "--init-onnx", plain])
        shutil.rmtree(motion_run, ignore_errors=True)
        man = os.path.join(self.data, "manifest.json")
        with open(man) as f:
            m = json.load(f)
        for p in m["pairs"]:
            p["generator"] = "sim"
            mask = np.zeros((48, 64), np.uint8)
            mask[10:30, 20:44] = 255
            Image.fromarray(mask).save(os.path.join(self.data, p["id"], "moving.png"))
        with open(man, "w") as f:
            json.dump(m, f)
        self.run_train(motion_run, 4, extra=["--motion", "--init-onnx", plain, "--lr", "1e-2"])
        ck = torch.load(os.path.join(motion_run, "checkpoints", "last.pt"), weights_only=False)
        self.assertEqual(ck["step"], 4)
        ref = model.build("half")
        train.init_from_onnx(ref, plain, "half")
        for k, v in ref.state_dict().items():
            self.assertTrue(torch.equal(v, ck["model"][k]), k)
        fresh = model.build("half", motion=True).state_dict()
        self.assertFalse(torch.equal(fresh["motion.out.weight"], ck["model"]["motion.out.weight"]), "the head learned nothing")
        with open(os.path.join(motion_run, "log.jsonl")) as f:
            vals = [json.loads(line) for line in f if '"val"' in line]
        self.assertTrue(vals and all(np.isfinite(r["val_motion_loss"]) for r in vals))
        out = os.path.join(self.tmp, "motion.onnx")
        export.main(["--checkpoint", os.path.join(motion_run, "checkpoints", "last.pt"), "--out", out])
        meta = {p.key: p.value for p in onnx.load(out).metadata_props}
        self.assertEqual(meta["minnav.output_layout"], "flow_x,flow_y,log_sigma_x,log_sigma_y,moving_logit")
        x = np.random.default_rng(3).random((1, 6, 48, 64)).astype(np.float32)
        y5 = onnxruntime.InferenceSession(out, providers=["CPUExecutionProvider"]).run(None, {"frames": x})[0]
        y4 = onnxruntime.InferenceSession(plain, providers=["CPUExecutionProvider"]).run(None, {"frames": x})[0]
        self.assertEqual(y5.shape, (1, 5, 48, 64))
        np.testing.assert_allclose(y5[:, :4], y4, atol=1e-5)
        report = run_eval(out, self.data, "--split", "val", "--motion-gates", "1e-9,0.999999")
        n_val = len(data.load_split(self.data, "val", log=None))
        self.assertIn(f"motion probability over 1e-09 on 25+ static pixels in {n_val} of {n_val} pairs", report)
        self.assertIn("recall 1.000", report.split("over 1e-09")[1].split("\n")[0])
        # by the object's size: the 480-pixel square, seen in every pair at a gate of 1e-9
        import contextlib
        import io

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            motion_by_size.main([out, self.data, "--gate", "1e-9"])
        self.assertIn(f"object 400-1500 px: {n_val} pairs, seen in {n_val}, mean share of its pixels over the gate 1.00", buf.getvalue())
        # enlarged twice the square keeps its class (sizes at the data's resolution) and is seen
        # with 4 x 25 pixels over the gate
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            motion_by_size.main([out, self.data, "--gate", "1e-9", "--scale", "2"])
        self.assertIn("frames enlarged 2 times", buf.getvalue())
        self.assertIn(f"object 400-1500 px: {n_val} pairs, seen in {n_val}, mean share of its pixels over the gate 1.00", buf.getvalue())
        frames = np.arange(2 * 3 * 4, dtype=np.uint8).reshape(2, 3, 4)
        big, mask = motion_by_size.enlarge(frames, np.eye(3, 4, dtype=bool), 2)
        self.assertEqual((big.shape, mask.shape, int(mask.sum())), ((2, 6, 8), (6, 8), 12))
        with self.assertRaises(SystemExit):  # no enlargement below 1
            motion_by_size.main([out, self.data, "--scale", "0"])
        with self.assertRaises(SystemExit):  # a model without the head
            motion_by_size.main([plain, self.data])
        # the run's summary reports the head's validation loss, and its best
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            summary.main([os.path.join(motion_run, "log.jsonl")])
        best = min(r["val_motion_loss"] for r in vals)
        self.assertIn(f"best val motion loss {best:.4f} at step", buf.getvalue())
        # its fixture has the head's probability, as ONNX Runtime gives it
        fx = os.path.join(self.tmp, "fixture")
        ck_path = os.path.join(motion_run, "checkpoints", "last.pt")
        fixture.main(["--checkpoint", ck_path, "--pair", os.path.join(self.data, "00000"), "--onnx", out, "--out", fx])
        mv = data.read_flo(os.path.join(fx, "moving.flo"))
        f1, f2 = (np.asarray(Image.open(os.path.join(fx, n))) for n in ("frame1.png", "frame2.png"))
        x = np.concatenate([np.repeat(f[None], 3, axis=0) for f in (f1, f2)]).astype(np.float32)[None] / 255.0
        y = onnxruntime.InferenceSession(out, providers=["CPUExecutionProvider"]).run(None, {"frames": x})[0][0]
        self.assertLess(np.abs(1.0 / (1.0 + np.exp(-y[4])) - mv[:, :, 0]).max(), 1e-4)
        # the wide head, from the small head's file: its head starts fresh, the flow stays the
        # plain model's, the export says which head it has, and a resume with the other head stops
        wide_run = os.path.join(self.tmp, "wide")
        self.run_train(wide_run, 8, extra=["--motion", "--motion-head", "wide", "--init-onnx", out, "--lr", "1e-2"])
        ck = torch.load(os.path.join(wide_run, "checkpoints", "last.pt"), weights_only=False)
        for k, v in ref.state_dict().items():
            self.assertTrue(torch.equal(v, ck["model"][k]), k)
        self.assertIn("motion.context.weight", ck["model"])
        wide = os.path.join(self.tmp, "wide.onnx")
        export.main(["--checkpoint", os.path.join(wide_run, "checkpoints", "last.pt"), "--out", wide])
        meta = {p.key: p.value for p in onnx.load(wide).metadata_props}
        self.assertEqual(meta["minnav.motion_head"], "wide")
        x = np.random.default_rng(3).random((1, 6, 48, 64)).astype(np.float32)  # y5's and y4's input
        yw = onnxruntime.InferenceSession(wide, providers=["CPUExecutionProvider"]).run(None, {"frames": x})[0]
        self.assertEqual(yw.shape, (1, 5, 48, 64))
        np.testing.assert_allclose(yw[:, :4], y4, atol=1e-5)
        self.assertGreater(np.abs(yw[:, 4] - y5[:, 4]).max(), 1e-3)
        with self.assertRaises(SystemExit):
            self.run_train(wide_run, 10, resume=True, extra=["--motion"])
        # the twin head, from the plain model: its encoder starts as the flow network's (the
        # residual's input weights at 0) and learns, the flow stays the plain model's, and its
        # export runs in ONNX Runtime with the plain model's four channels
        twin = model.build("half", "twin")
        train.init_from_onnx(twin, plain, "half")
        w = twin.motion.enc1[0][0].weight
        self.assertTrue(torch.equal(w[:, :6], ref.enc1[0][0].weight) and not w[:, 6:].any())
        self.assertTrue(torch.equal(twin.motion.enc4[1].c2.weight, ref.enc4[1].c2.weight))
        twin_run = os.path.join(self.tmp, "twin")
        self.run_train(twin_run, 4, extra=["--motion", "--motion-head", "twin", "--init-onnx", plain, "--lr", "1e-2"])
        ck = torch.load(os.path.join(twin_run, "checkpoints", "last.pt"), weights_only=False)
        for k, v in ref.state_dict().items():
            self.assertTrue(torch.equal(v, ck["model"][k]), k)
            if k.startswith("enc") and k.endswith("weight"):
                self.assertFalse(torch.equal(v, ck["model"]["motion." + k]), f"the twin's {k} learned nothing")
        twin_out = os.path.join(self.tmp, "twin.onnx")
        export.main(["--checkpoint", os.path.join(twin_run, "checkpoints", "last.pt"), "--out", twin_out])
        self.assertEqual({p.key: p.value for p in onnx.load(twin_out).metadata_props}["minnav.motion_head"], "twin")
        yt = onnxruntime.InferenceSession(twin_out, providers=["CPUExecutionProvider"]).run(None, {"frames": x})[0]
        self.assertEqual(yt.shape, (1, 5, 48, 64))
        np.testing.assert_allclose(yt[:, :4], y4, atol=1e-5)
        with self.assertRaises(SystemExit):
            train.parse_args(["--data", self.data, "--run-dir", motion_run, "--motion", "--moving-weight", "2"])
        with self.assertRaises(ValueError):
            model.build("half").forward_motion(torch.zeros(1, 6, 32, 48))

    def test_resume_matches_uninterrupted_run(self):
        a, b = os.path.join(self.tmp, "a"), os.path.join(self.tmp, "b")
        self.run_train(a, 4)
        self.run_train(b, 2)
        self.run_train(b, 4, resume=True)
        wa = torch.load(os.path.join(a, "checkpoints", "last.pt"), weights_only=False)
        wb = torch.load(os.path.join(b, "checkpoints", "last.pt"), weights_only=False)
        self.assertEqual(wa["step"], 4)
        self.assertEqual(wb["step"], 4)
        for k in wa["model"]:
            self.assertTrue(torch.equal(wa["model"][k], wb["model"][k]), k)
        with open(os.path.join(a, "log.jsonl")) as f:
            recs = [json.loads(line) for line in f]
        vals = [r for r in recs if r["kind"] == "val"]
        self.assertEqual([r["step"] for r in vals], [2, 4])
        self.assertTrue(all(np.isfinite(r["val_epe"]) for r in vals))
        self.assertTrue(os.path.exists(os.path.join(a, "checkpoints", "best.pt")))

    def test_export_loads_in_onnxruntime(self):
        run = os.path.join(self.tmp, "run")
        self.run_train(run, 2)
        out = os.path.join(self.tmp, "m.onnx")
        export.main(["--checkpoint", os.path.join(run, "checkpoints", "best.pt"), "--out", out])
        m = onnx.load(out)
        self.assertLessEqual(m.ir_version, 8)
        self.assertEqual({o.domain: o.version for o in m.opset_import}.get(""), 17)
        meta = {p.key: p.value for p in m.metadata_props}
        self.assertEqual(meta["minnav.output_layout"], "flow_x,flow_y,log_sigma_x,log_sigma_y")
        self.assertEqual(meta["minnav.input_normalisation"], "gray/255")
        self.assertEqual(meta["minnav.size_multiple"], "16")
        self.assertEqual(meta["minnav.variant"], "half")
        self.assertEqual(meta["minnav.train_steps"], "2")
        for k in ("minnav.input_layout", "minnav.val_epe"):
            self.assertIn(k, meta)
        sess = onnxruntime.InferenceSession(out, providers=["CPUExecutionProvider"])
        for w, h in ((64, 48), (160, 112)):
            y = sess.run(None, {"frames": np.random.rand(1, 6, h, w).astype(np.float32)})[0]
            self.assertEqual(y.shape, (1, 4, h, w))
            self.assertTrue(np.isfinite(y).all())
        # the evaluator reads the model and the split; its EPE matches a direct computation
        reported = float(run_eval(out, self.data, "--split", "val").split("EPE ")[1].split()[0])
        e_sum, n_sum = 0.0, 0
        for frames, flow, _ in data.load_split(self.data, "val", log=None):
            y = sess.run(None, {"frames": frames[None].astype(np.float32) / 255.0})[0]
            s, n = loss.epe_sums(torch.from_numpy(y[:, :2]), torch.from_numpy(flow[None]))
            e_sum, n_sum = e_sum + s, n_sum + n
        self.assertAlmostEqual(reported, e_sum / n_sum, places=3)
        # sigma gates: every sigma is above 0 and none above 1e6 (these pairs have no moving object)
        report = run_eval(out, self.data, "--split", "val", "--sigma-gates", "0,1e6")
        n_val = len(data.load_split(self.data, "val", log=None))
        self.assertIn(f"sigma over 0 px on 25+ static pixels in {n_val} of {n_val} pairs", report)
        self.assertIn(f"sigma over 1e+06 px on 25+ static pixels in 0 of {n_val} pairs", report)
        diffs = export.compare(model.build("half").eval(), out, [(64, 48)])
        # an untrained net with other weights must not match: the comparison can fail
        self.assertGreater(max(diffs.values()), 1e-3)

    def test_init_from_export_restores_weights_and_step(self):
        run = os.path.join(self.tmp, "run")
        self.run_train(run, 2)
        out = os.path.join(self.tmp, "m.onnx")
        export.main(["--checkpoint", os.path.join(run, "checkpoints", "best.pt"), "--out", out])
        net = model.build("half")
        self.assertEqual(train.init_from_onnx(net, out, "half"), 2)
        ck = torch.load(os.path.join(run, "checkpoints", "best.pt"), weights_only=False)
        for k, v in net.state_dict().items():
            self.assertTrue(torch.equal(v, ck["model"][k].cpu()), k)
        # a new run started from it counts on from the exported step
        again = os.path.join(self.tmp, "again")
        argv = ["--data", self.data, "--variant", "half", "--width", "48", "--height", "32", "--batch", "2",
                "--steps", "3", "--val-every", "1", "--val-count", "2", "--log-every", "1", "--run-dir", again,
                "--init-onnx", out]
        train.main(argv)
        self.assertEqual(torch.load(os.path.join(again, "checkpoints", "last.pt"), weights_only=False)["step"], 3)
        with self.assertRaises(train.InitError):
            train.init_from_onnx(model.build("full"), out, "full")
        bad = os.path.join(self.tmp, "bad.onnx")
        with open(bad, "wb") as f:
            f.write(b"not a model")
        with self.assertRaises(train.InitError):
            train.init_from_onnx(model.build("half"), bad, "half")

    def test_fixture_matches_its_model_and_refuses_another(self):
        run = os.path.join(self.tmp, "run")
        self.run_train(run, 2)
        ck = os.path.join(run, "checkpoints", "best.pt")
        out = os.path.join(self.tmp, "m.onnx")
        export.main(["--checkpoint", ck, "--out", out])
        fx = os.path.join(self.tmp, "fixture")
        fixture.main(["--checkpoint", ck, "--pair", os.path.join(self.data, "00000"), "--onnx", out, "--out", fx])
        f1 = np.asarray(Image.open(os.path.join(fx, "frame1.png")))
        # 64x48 cropped to sides that are multiples of 32, 8-bit grayscale
        self.assertEqual((f1.shape, f1.dtype), ((32, 64), np.uint8))
        flow, sigma = data.read_flo(os.path.join(fx, "flow.flo")), data.read_flo(os.path.join(fx, "sigma.flo"))
        self.assertEqual(flow.shape, (32, 64, 2))
        self.assertTrue((sigma > 0).all())
        # the written flow is the ONNX model's output on the written frames
        f2 = np.asarray(Image.open(os.path.join(fx, "frame2.png")))
        x = np.concatenate([np.repeat(f[None], 3, axis=0) for f in (f1, f2)]).astype(np.float32)[None] / 255.0
        sess = onnxruntime.InferenceSession(out, providers=["CPUExecutionProvider"])
        y = sess.run(None, {"frames": x})[0][0]
        self.assertLess(np.abs(y[0] - flow[:, :, 0]).max(), 1e-4)
        self.assertLess(np.abs(np.exp(y[3]) - sigma[:, :, 1]).max(), 1e-4)
        # a model of other weights is refused, so a fixture cannot belong to another checkpoint
        other = os.path.join(self.tmp, "other.onnx")
        export.main(["--random", "half", "--out", other])
        with self.assertRaises(SystemExit):
            fixture.main(["--checkpoint", ck, "--pair", os.path.join(self.data, "00000"), "--onnx", other, "--out", fx])
        # the export's own weights in PyTorch give the checkpoint's fixture
        fx2 = os.path.join(self.tmp, "fixture-from-onnx")
        fixture.main(["--from-onnx", "--pair", os.path.join(self.data, "00000"), "--onnx", out, "--out", fx2])
        self.assertEqual(data.read_flo(os.path.join(fx2, "flow.flo")).tolist(), flow.tolist())
        with self.assertRaises(SystemExit):
            fixture.main(["--from-onnx", "--pair", os.path.join(self.data, "00000"), "--out", fx2])


if __name__ == "__main__":
    unittest.main(verbosity=2)
