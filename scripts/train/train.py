"""Trains the MinNav flow + uncertainty network on `minnav gen-data` output.

    .venv-train/bin/python scripts/train/train.py --data data/mixed --variant half \
        --width 256 --height 192 --steps 200000 --threads 1 --run-dir models/train/half
    # continue where it stopped (same arguments plus --resume):
    .venv-train/bin/python scripts/train/train.py ... --resume

Writes RUN_DIR/log.jsonl (one JSON object a line: kind "train" with loss, per-level loss, batch
EPE, samples/s; kind "val" with validation EPE and loss) and RUN_DIR/checkpoints/{last,best}.pt
(ignored by git). Loss: paper Eq. 1 summed over the five levels (loss.py); Adam.
Deterministic: the same seed and arguments give the same batches and, on one thread, the same
weights; --resume continues the same batch sequence.
"""

import argparse
import json
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from data import BatchSampler, DataError, crop_to_multiple, load_split  # noqa: E402
from loss import epe_sums, motion_counts, motion_loss, moving_sigma_loss, multiscale_loss  # noqa: E402
from model import MOTION_HEADS, SIZE_MULTIPLE, VARIANTS, build, checkpoint_motion, count_params  # noqa: E402


def parse_args(argv=None):
    a = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument(
        "--data",
        required=True,
        nargs="+",
        help="folders written by `minnav gen-data` (manifest.json inside): training pairs from all, "
        "validation pairs from the first",
    )
    a.add_argument("--variant", choices=sorted(VARIANTS), default="half")
    a.add_argument("--width", type=int, default=256, help="training crop width (multiple of 16)")
    a.add_argument("--height", type=int, default=192, help="training crop height (multiple of 16)")
    a.add_argument("--batch", type=int, default=8)
    a.add_argument("--lr", type=float, default=2e-4)
    a.add_argument("--steps", type=int, default=100000, help="total optimiser steps")
    a.add_argument("--max-flow", type=float, default=128.0, help="training flow over this magnitude (px) is masked; 0: keep all")
    a.add_argument("--clip", type=float, default=10.0, help="gradient-norm clip (0: off)")
    a.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--run-dir", required=True, help="log.jsonl and checkpoints/ go here")
    a.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoints/last.pt")
    a.add_argument(
        "--init-onnx",
        metavar="FILE",
        help="start a new run from the weights of an exported model (e.g. models/minnav_flow.onnx) "
        "at the step its metadata names; Adam's state starts afresh",
    )
    a.add_argument("--log-every", type=int, default=50)
    a.add_argument("--val-every", type=int, default=1000)
    a.add_argument("--val-count", type=int, default=200, help="validation pairs used (first N of the split)")
    a.add_argument("--train-limit", type=int, default=None, help="use only the first N training pairs")
    a.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    a.add_argument(
        "--moving-weight",
        type=float,
        default=0.0,
        help="extra loss weight of pixels on objects that move on their own (moving.png): each counts 1 + this; 0: all alike",
    )
    a.add_argument(
        "--moving-sigma-px",
        type=float,
        default=0.0,
        help="sigma (pixels) that the finest level is pushed up to at least on objects that move on their own "
        "(a hinge on log sigma, loss.moving_sigma_loss); 0: off",
    )
    a.add_argument(
        "--moving-sigma-weight", type=float, default=1.0, help="weight of that hinge beside the likelihood loss"
    )
    a.add_argument(
        "--motion",
        action="store_true",
        help="train the motion head (model.MotionHead) on moving.png with the flow network frozen: "
        "only the 3-D generator's pairs (their masks say which pixels move on their own), best "
        "checkpoint by validation motion loss; --init-onnx a flow model to start from",
    )
    a.add_argument(
        "--motion-pos-weight",
        type=float,
        default=10.0,
        help="with --motion: weight of a moving pixel against a static one in the cross-entropy",
    )
    a.add_argument(
        "--motion-head",
        choices=MOTION_HEADS,
        default="small",
        help="with --motion: small (model.MotionHead, 1/8 and 1/4 features), wide "
        "(model.WideMotionHead: 1/16 to 1/2 features, dilated convolutions, a global context), "
        "warp (model.WarpMotionHead: the wide head with the photometric residual of the flow) or "
        "twin (model.TwinMotionHead: the wide head over a trainable twin of the flow encoder, "
        "started from its weights, that also reads the residual)",
    )
    args = a.parse_args(argv)
    if not args.motion_pos_weight > 0:
        a.error(f"--motion-pos-weight {args.motion_pos_weight} must be positive")
    if args.motion and (args.moving_weight > 0 or args.moving_sigma_px > 0):
        a.error("--motion trains the motion head alone (the flow is frozen): drop --moving-weight and --moving-sigma-px")
    for name in ("width", "height"):
        v = getattr(args, name)
        if v <= 0 or v % SIZE_MULTIPLE:
            a.error(f"--{name} {v} must be a positive multiple of {SIZE_MULTIPLE}")
    if args.batch <= 0 or args.steps <= 0 or args.threads <= 0:
        a.error("--batch, --steps and --threads must be positive")
    if not args.moving_weight >= 0:
        a.error(f"--moving-weight {args.moving_weight} must be 0 or more")
    if not (args.moving_sigma_px >= 0 and args.moving_sigma_weight >= 0):
        a.error("--moving-sigma-px and --moving-sigma-weight must be 0 or more")
    if args.resume and args.init_onnx:
        a.error("--resume and --init-onnx exclude each other: --resume continues RUN_DIR's own checkpoint")
    return args


def save_atomic(obj, path):
    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)


class InitError(Exception):
    pass


@torch.no_grad()
def init_from_onnx(net, path, variant):
    """Load the weights of a model written by export.py into `net`; returns the training step
    its metadata records. The exporter names each initializer `net.<state_dict key>`."""
    try:
        import onnx
        from onnx import numpy_helper
    except ImportError as e:
        raise InitError(f"--init-onnx needs the onnx package ({e}): run scripts/train/setup.sh")
    try:
        model = onnx.load(path)
    except Exception as e:  # onnx raises several kinds for unreadable or non-ONNX files
        raise InitError(f"cannot read {path} as an ONNX model: {e}")
    meta = {p.key: p.value for p in model.metadata_props}
    if meta.get("minnav.variant") != variant:
        raise InitError(f"{path} holds variant {meta.get('minnav.variant')!r}, not {variant!r}: pass --variant to match")
    weights = {
        i.name.removeprefix("net."): torch.from_numpy(numpy_helper.to_array(i).copy())
        for i in model.graph.initializer
        if i.name.startswith("net.")
    }
    own = net.state_dict()
    # A motion head of another kind than the network's (model.MOTION_HEADS) is not loaded: the
    # network's head keeps its initialisation, as it does when the file has none.
    if any(k.startswith("motion.") for k in weights):
        kind = meta.get("minnav.motion_head", "small")
        if kind != net.motion_kind:
            print(f"{path}: its {kind} motion head is not loaded into a network with {net.motion_kind or 'no'} motion head", flush=True)
            weights = {k: v for k, v in weights.items() if not k.startswith("motion.")}
    # A motion head the file lacks keeps its initialisation (train.py --motion starts it there).
    missing = sorted(k for k in set(own) - set(weights) if not k.startswith("motion."))
    if missing:
        raise InitError(f"{path} lacks {len(missing)} weights of the network (first: {missing[0]}): was it written by export.py?")
    for k, v in own.items():
        if k not in weights:
            continue
        if weights[k].shape != v.shape:
            raise InitError(f"{path}: {k} has shape {tuple(weights[k].shape)}, the network {tuple(v.shape)}")
        v.copy_(weights[k])
    # A head with an encoder of its own (model.TwinMotionHead) that the file did not hold starts
    # at the flow network's encoder.
    if net.motion is not None and hasattr(net.motion, "copy_encoder") and not any(k.startswith("motion.") for k in weights):
        net.motion.copy_encoder(net)
    try:
        return int(meta.get("minnav.train_steps", "0"))
    except ValueError:
        raise InitError(f"{path}: metadata minnav.train_steps {meta['minnav.train_steps']!r} is not a step count")


@torch.no_grad()
def validate_motion(net, val, device, pos_weight):
    """(mean motion loss, pixel precision, pixel recall at logit 0) over the 3-D pairs of `val`."""
    net.eval()
    l_sum, n, tp, fp, fn = 0.0, 0, 0, 0, 0
    for frames, flow, entry in val:
        if entry.get("generator") != "sim" or entry.get("moving") is None:
            continue
        fr, fl = crop_to_multiple(frames, flow, SIZE_MULTIPLE)
        x = torch.from_numpy(np.ascontiguousarray(fr, np.float32)[None] / 255.0).to(device)
        mv = torch.from_numpy(np.ascontiguousarray(entry["moving"][: fl.shape[1], : fl.shape[2]], np.float32)[None, None]).to(device)
        _, logit = net.forward_motion(x)
        l_sum, n = l_sum + float(motion_loss(logit, mv, pos_weight)), n + 1
        a, b, c = motion_counts(logit, mv)
        tp, fp, fn = tp + a, fp + b, fn + c
    net.train()
    return l_sum / max(n, 1), tp / max(tp + fp, 1), tp / max(tp + fn, 1)


@torch.no_grad()
def validate(net, val, device):
    """(EPE, loss, EPE on the pixels of objects that move on their own or None where the
    split has none) over the validation pairs."""
    net.eval()
    e_sum, n_px, l_sum, em_sum, nm_px = 0.0, 0, 0.0, 0.0, 0
    for frames, flow, entry in val:
        fr, fl = crop_to_multiple(frames, flow, SIZE_MULTIPLE)
        x = torch.from_numpy(np.ascontiguousarray(fr, np.float32)[None] / 255.0).to(device)
        q = torch.from_numpy(np.ascontiguousarray(fl)[None]).to(device)
        preds = net(x)
        loss, _ = multiscale_loss(preds, q)
        s, n = epe_sums(preds[-1][:, :2], q)
        e_sum, n_px, l_sum = e_sum + s, n_px + n, l_sum + float(loss)
        if entry.get("moving") is not None and entry["moving"].any():
            mv = torch.from_numpy(entry["moving"][: fl.shape[1], : fl.shape[2]]).to(device)
            qm = torch.where(mv[None, None], q, torch.full_like(q, 1e10))
            s, n = epe_sums(preds[-1][:, :2], qm)
            em_sum, nm_px = em_sum + s, nm_px + n
    net.train()
    return e_sum / max(n_px, 1), l_sum / max(len(val), 1), (em_sum / nm_px if nm_px else None)


def main(argv=None):
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    device = torch.device(args.device)
    ckpt_dir = os.path.join(args.run_dir, "checkpoints")
    os.makedirs(ckpt_dir, exist_ok=True)
    last_path, best_path = os.path.join(ckpt_dir, "last.pt"), os.path.join(ckpt_dir, "best.pt")
    log_path = os.path.join(args.run_dir, "log.jsonl")

    # channels-last: oneDNN's convolutions run about 25 % faster so on CPU (measured with
    # throughput.py's setup), same results up to float rounding order.
    cl = torch.channels_last
    net = build(args.variant, args.motion and args.motion_head).to(device, memory_format=cl)
    # With --motion only the head learns; the flow network's weights stay those it started from.
    opt = torch.optim.Adam(net.motion.parameters() if args.motion else net.parameters(), lr=args.lr)
    step, best_epe = 0, float("inf")
    if args.resume:
        if not os.path.exists(last_path):
            sys.exit(f"error: --resume given but {last_path} does not exist: start without --resume")
        ck = torch.load(last_path, map_location=device, weights_only=False)
        if ck["variant"] != args.variant:
            sys.exit(f"error: {last_path} holds variant {ck['variant']}, not {args.variant}: pass --variant {ck['variant']}")
        if bool(ck["args"].get("motion")) != args.motion:
            fix = "drop --motion" if args.motion else "pass --motion"
            sys.exit(f"error: {last_path} was trained {'without' if args.motion else 'with'} --motion: {fix}")
        if args.motion and checkpoint_motion(ck["args"]) != args.motion_head:
            kind = checkpoint_motion(ck["args"])
            sys.exit(f"error: {last_path} holds the {kind} motion head, not {args.motion_head}: pass --motion-head {kind}")
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        for g in opt.param_groups:
            g["lr"] = args.lr
        step, best_epe = ck["step"], ck["best_val_epe"]
        best_what = "val motion loss" if args.motion else "val EPE"
        print(f"resumed from {last_path} at step {step} (best {best_what} {best_epe:.4f})", flush=True)
    elif os.path.exists(last_path):
        sys.exit(f"error: {last_path} exists: pass --resume to continue it, or choose another --run-dir")
    elif args.init_onnx:
        try:
            step = init_from_onnx(net, args.init_onnx, args.variant)
        except InitError as e:
            sys.exit(f"error: {e}")
        print(f"initialised from {args.init_onnx} (step {step}); Adam starts afresh", flush=True)

    try:
        train = [p for d in args.data for p in load_split(d, "train")][: args.train_limit]
        if args.motion:
            # 2-D pairs' masks are all 0 though their layers move: they would teach the head nothing true.
            train = [p for p in train if p[2].get("generator") == "sim"]
            if not train:
                raise DataError("--motion needs 3-D pairs (gen-data --kind sim or mixed) among --data")
        val = load_split(args.data[0], "val", args.val_count)
        sampler = BatchSampler(
            train, args.batch, args.width, args.height, args.seed, args.max_flow if args.max_flow > 0 else None
        )
    except DataError as e:
        sys.exit(f"error: {e}")
    if sampler.skipped:
        print(f"skipped {sampler.skipped} training pairs smaller than {args.width}x{args.height}", flush=True)
    if not val:
        sys.exit(f"error: {args.data[0]} has no val pairs in its manifest: regenerate with a val split")
    print(
        f"variant {args.variant}: {count_params(net)} parameters; {len(sampler.samples)} training pairs, "
        f"{len(val)} val; crops {args.width}x{args.height}, batch {args.batch}, lr {args.lr}, "
        f"{args.threads} thread(s), device {device}",
        flush=True,
    )

    def checkpoint(path):
        save_atomic(
            {
                "model": net.state_dict(),
                "optimizer": opt.state_dict(),
                "step": step,
                "best_val_epe": best_epe,
                "variant": args.variant,
                "args": vars(args),
            },
            path,
        )

    log = open(log_path, "a")
    net.train()
    t_last, n_last = time.time(), 0
    run_loss, run_epe, run_levels = 0.0, 0.0, None
    while step < args.steps:
        xb, yb, mb = sampler.batch_at(step, with_moving=True)
        x = torch.from_numpy(xb).to(device).contiguous(memory_format=cl)
        q = torch.from_numpy(yb).to(device)
        mv = torch.from_numpy(mb).to(device)
        w = 1.0 + args.moving_weight * mv if args.moving_weight > 0 else None
        if args.motion:
            preds, logit = net.forward_motion(x, freeze_flow=True)
            loss = motion_loss(logit, mv, args.motion_pos_weight)
            with torch.no_grad():
                _, levels = multiscale_loss(preds, q)
        else:
            preds = net(x)
            loss, levels = multiscale_loss(preds, q, w)
        if args.moving_sigma_px > 0:
            loss = loss + args.moving_sigma_weight * moving_sigma_loss(preds[-1], mv, q, args.moving_sigma_px)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if args.clip > 0:
            torch.nn.utils.clip_grad_norm_(net.parameters(), args.clip)
        opt.step()
        step += 1
        with torch.no_grad():
            s, n = epe_sums(preds[-1][:, :2].detach(), q)
        run_loss += float(loss.detach())
        run_epe += s / max(n, 1)
        run_levels = levels if run_levels is None else [a + b for a, b in zip(run_levels, levels)]
        n_last += 1
        if step % args.log_every == 0 or step == args.steps:
            dt = time.time() - t_last
            rec = {
                "kind": "train",
                "step": step,
                "loss": run_loss / n_last,
                "level_loss": [v / n_last for v in run_levels],
                "batch_epe": run_epe / n_last,
                "samples_per_s": n_last * args.batch / dt,
                "lr": args.lr,
                "time": time.time(),
            }
            log.write(json.dumps(rec) + "\n")
            log.flush()
            print(
                f"step {step}: loss {rec['loss']:.4f} batch EPE {rec['batch_epe']:.3f} "
                f"{rec['samples_per_s']:.1f} samples/s",
                flush=True,
            )
            t_last, n_last, run_loss, run_epe, run_levels = time.time(), 0, 0.0, 0.0, None
        if step % args.val_every == 0 or step == args.steps:
            if args.motion:
                # The flow is frozen: the head's own loss picks the best checkpoint ("best_val_epe"
                # then holds that loss).
                mloss, prec, rec_ = validate_motion(net, val, device, args.motion_pos_weight)
                improved = mloss < best_epe
                if improved:
                    best_epe = mloss
                rec = {"kind": "val", "step": step, "val_motion_loss": mloss, "val_motion_precision": prec,
                       "val_motion_recall": rec_, "time": time.time()}
                msg = f"step {step}: val motion loss {mloss:.4f} (best {best_epe:.4f}) precision {prec:.3f} recall {rec_:.3f}"
            else:
                epe, vloss, epe_moving = validate(net, val, device)
                improved = epe < best_epe
                if improved:
                    best_epe = epe
                rec = {"kind": "val", "step": step, "val_epe": epe, "val_loss": vloss, "time": time.time()}
                moving_txt = ""
                if epe_moving is not None:
                    rec["val_epe_moving"] = epe_moving
                    moving_txt = f" EPE on moving objects {epe_moving:.4f}"
                msg = f"step {step}: val EPE {epe:.4f} (best {best_epe:.4f}) val loss {vloss:.4f}{moving_txt}"
            log.write(json.dumps(rec) + "\n")
            log.flush()
            print(msg, flush=True)
            if improved:
                checkpoint(best_path)
            checkpoint(last_path)
            t_last = time.time()  # keep validation out of the throughput figure
    log.close()


if __name__ == "__main__":
    main()
