"""Exports a trained checkpoint to ONNX for ONNX Runtime 1.17 and newer, and checks it.

    .venv-train/bin/python scripts/train/export.py \
        --checkpoint models/train/half/checkpoints/best.pt --out models/minnav_flow.onnx

torch's legacy (TorchScript) exporter, opset 17, IR version 8, dynamic batch, height and width.
The graph is model.ExportWrapper: input "frames" N x 6 x H x W float32, output "flow" N x 4 x H x W.
Metadata (model.metadata_props), read by the Rust side (flow::onnx):

  minnav.input_layout        NCHW float32; channels frame1 (earlier) R,G,B then frame2 (later) R,G,B
  minnav.input_normalisation "gray/255": each frame converted to 8-bit grayscale, replicated to
                             its three channels, every channel value / 255 (0..1), no mean/std
  minnav.output_layout       "flow_x,flow_y,log_sigma_x,log_sigma_y", and ",moving_logit" where the
                             network has a motion head (model.MotionHead): a fifth channel, the
                             logit that the pixel lies on an object that moves on its own
  minnav.output_units        flow in input pixels, frame1 -> frame2, x right, y down;
                             sigma = exp(log_sigma) = softplus(U) + 1e-3 (paper Eq. 1)
  minnav.size_multiple       16 (H and W must be multiples; pad, then crop the output)
  minnav.variant, minnav.params, minnav.train_steps, minnav.train_size, minnav.val_epe

Afterwards it runs the file in ONNX Runtime at two sizes and compares with PyTorch.
"""

import argparse
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from model import SIZE_MULTIPLE, ExportWrapper, build, checkpoint_motion, count_params, motion_head_kind  # noqa: E402

OPSET = 17
IR_VERSION = 8
OUTPUT_LAYOUT = "flow_x,flow_y,log_sigma_x,log_sigma_y"
MOTION_CHANNEL = "moving_logit"


def metadata(variant, params, steps, train_size, val_epe, motion=False):
    meta = {
        "minnav.input_layout": "NCHW float32, 6 channels: frame1 (earlier) R,G,B then frame2 (later) R,G,B",
        "minnav.input_normalisation": "gray/255",
        "minnav.input_normalisation_doc": (
            "each frame converted to 8-bit grayscale and replicated to its 3 channels; "
            "every channel = value / 255 (range 0..1), no mean or std"
        ),
        "minnav.output_layout": OUTPUT_LAYOUT,
        "minnav.output_units": (
            "flow_x, flow_y in input pixels from frame1 to frame2 (x right, y down); "
            "sigma = exp(log_sigma) = softplus(U) + 1e-3 per component, trained with the paper's "
            "Eq. 1, whose optimum is sigma = sqrt(expected |error| in pixels)"
        ),
        "minnav.size_multiple": str(SIZE_MULTIPLE),
        "minnav.variant": variant,
        "minnav.params": str(params),
        "minnav.train_steps": str(steps),
        "minnav.train_size": train_size,
        "minnav.val_epe": "" if val_epe is None else f"{val_epe:.4f}",
    }
    if motion:
        meta["minnav.output_layout"] = f"{OUTPUT_LAYOUT},{MOTION_CHANNEL}"
        meta["minnav.output_units"] += (
            f"; {MOTION_CHANNEL}: logit (sigmoid -> probability) that the pixel lies on an object that "
            "moves on its own, from a head trained on those masks with the flow frozen"
        )
        # The flow of a head-only run is that of the model it started from; its val EPE is not
        # the checkpoint's to give (train.py keeps the head's loss in best_val_epe then).
        meta["minnav.val_epe"] = ""
        meta["minnav.motion_head"] = motion_head_kind(motion)
        meta["minnav.motion_val_loss"] = "" if val_epe is None else f"{val_epe:.4f}"
    return meta


def export(net, path, meta):
    import onnx

    wrapper = ExportWrapper(net).eval()
    dummy = torch.zeros(1, 6, 96, 128)
    torch.onnx.export(
        wrapper,
        (dummy,),
        path,
        dynamo=False,
        opset_version=OPSET,
        input_names=["frames"],
        output_names=["flow"],
        dynamic_axes={"frames": {0: "batch", 2: "height", 3: "width"}, "flow": {0: "batch", 2: "height", 3: "width"}},
    )
    m = onnx.load(path)
    if m.ir_version > IR_VERSION:
        # Opset 17 is within IR 8; newer onnx packages stamp a newer IR by default.
        m.ir_version = IR_VERSION
    opsets = {o.domain: o.version for o in m.opset_import}
    if opsets.get("", opsets.get("ai.onnx")) != OPSET:
        raise SystemExit(f"error: exported opset {opsets}, expected {OPSET}")
    del m.metadata_props[:]
    for k, v in meta.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.checker.check_model(m)
    onnx.save(m, path)
    return m


def compare(net, path, sizes, seed=0):
    """Max |torch - ORT| over the output, per (w, h)."""
    import onnxruntime as ort

    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    wrapper = ExportWrapper(net).eval()
    g = torch.Generator().manual_seed(seed)
    diffs = {}
    for w, h in sizes:
        x = torch.rand(1, 6, h, w, generator=g)
        with torch.no_grad():
            ref = wrapper(x).numpy()
        got = sess.run(None, {"frames": x.numpy()})[0]
        if got.shape != ref.shape:
            raise SystemExit(f"error: ONNX Runtime output {got.shape}, PyTorch {ref.shape} at {w}x{h}")
        diffs[(w, h)] = float(np.abs(got - ref).max())
    return diffs


def main(argv=None):
    a = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("--checkpoint", help="a train.py checkpoint (best.pt or last.pt)")
    a.add_argument("--random", choices=["full", "half"], help="export an untrained network of this variant instead")
    a.add_argument("--motion", action="store_true", help="with --random: with a motion head (a fifth output channel)")
    a.add_argument("--out", required=True)
    a.add_argument("--tolerance", type=float, default=1e-4, help="max |torch - ORT| accepted")
    args = a.parse_args(argv)
    torch.set_num_threads(1)
    if bool(args.checkpoint) == bool(args.random):
        a.error("give exactly one of --checkpoint or --random")
    if args.checkpoint:
        if not os.path.exists(args.checkpoint):
            sys.exit(f"error: {args.checkpoint} not found: train first (train.py writes RUN_DIR/checkpoints/best.pt)")
        ck = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
        variant = ck["variant"]
        motion = checkpoint_motion(ck.get("args", {}))
        net = build(variant, motion)
        net.load_state_dict(ck["model"])
        steps = ck["step"]
        ta = ck.get("args", {})
        train_size = f"{ta.get('width')}x{ta.get('height')}"
        val_epe = ck.get("best_val_epe")
        if val_epe is not None and not np.isfinite(val_epe):
            val_epe = None
    else:
        torch.manual_seed(0)
        variant, net, steps, train_size, val_epe = args.random, build(args.random, args.motion), 0, "untrained", None
        motion = args.motion
    net.eval()
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    m = export(net, args.out, metadata(variant, count_params(net), steps, train_size, val_epe, motion))
    opset = {o.domain: o.version for o in m.opset_import}
    print(f"wrote {args.out}: variant {variant}, {count_params(net)} params, IR {m.ir_version}, opset {opset}")
    diffs = compare(net, args.out, [(128, 96), (320, 240)])
    for (w, h), d in diffs.items():
        print(f"  {w}x{h}: max |torch - onnxruntime| = {d:.3g}")
    worst = max(diffs.values())
    if worst > args.tolerance:
        sys.exit(f"error: ONNX Runtime differs from PyTorch by {worst:.3g} > {args.tolerance}")


if __name__ == "__main__":
    main()
