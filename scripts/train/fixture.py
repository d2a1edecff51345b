"""Writes the fixture that tests/onnx_reference.rs compares the Rust side (flow::onnx over ONNX
Runtime) against: one frame pair and PyTorch's output on it, from the checkpoint that was
exported as models/minnav_flow.onnx. Run it every time the model is exported:

    .venv-train/bin/python scripts/train/fixture.py \
        --checkpoint models/train/half/checkpoints/best.pt --pair data/eval320/000000 \
        --onnx models/minnav_flow.onnx --out tests/fixtures/onnx_reference

Writes OUT/frame1.png and OUT/frame2.png (8-bit grayscale, the pair's top-left crop to sides
that are multiples of 32, so no padding enters), OUT/flow.flo (flow_x, flow_y in pixels) and
OUT/sigma.flo (sigma_x, sigma_y = exp(log_sigma)), and for a model with a motion head OUT/moving.flo
(first component the probability of independent motion, sigmoid(moving_logit); second the logit).
With --onnx it first checks that the ONNX
file gives PyTorch's output on this input (to --tolerance), so the fixture cannot silently
belong to another checkpoint than the shipped model.

An export whose checkpoint is gone (checkpoints are not committed) gets its fixture with
--from-onnx in place of --checkpoint: PyTorch's network is then built as the file's metadata
says (variant, motion head) and takes the file's own weights (export.py names each initializer
after its state_dict key), so the comparison is still PyTorch's arithmetic against ONNX
Runtime's on the same weights:

    .venv-train/bin/python scripts/train/fixture.py --from-onnx \
        --onnx models/minnav_flow_motion_twin.onnx --pair tests/fixtures/onnx_reference \
        --out tests/fixtures/onnx_reference_twin
"""

import argparse
import os
import sys

import numpy as np
import torch
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from data import DataError, read_frame, write_flo  # noqa: E402
from model import ExportWrapper, build, checkpoint_motion  # noqa: E402

MULTIPLE = 32


def load(checkpoint):
    if not os.path.exists(checkpoint):
        sys.exit(f"error: {checkpoint} not found: train first (train.py writes RUN_DIR/checkpoints/best.pt)")
    ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    net = build(ck["variant"], checkpoint_motion(ck.get("args", {})))
    net.load_state_dict(ck["model"])
    return ExportWrapper(net).eval(), ck


def load_onnx(path):
    """The network that `path` (written by export.py) was exported from, with its weights."""
    import train

    try:
        import onnx

        meta = {p.key: p.value for p in onnx.load(path).metadata_props}
    except Exception as e:  # onnx raises several kinds for unreadable or non-ONNX files
        sys.exit(f"error: cannot read {path} as an ONNX model: {e}")
    variant = meta.get("minnav.variant")
    if variant is None:
        sys.exit(f"error: {path} has no minnav.variant metadata: was it written by export.py?")
    layout = meta.get("minnav.output_layout", "")
    motion = meta.get("minnav.motion_head", "small") if "moving_logit" in layout else False
    try:
        net = build(variant, motion)
        step = train.init_from_onnx(net, path, variant)
    except (ValueError, train.InitError) as e:
        sys.exit(f"error: {e}")
    return ExportWrapper(net).eval(), {"step": step, "variant": variant}


def main(argv=None):
    a = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("--checkpoint", help="the checkpoint exported as the shipped model")
    a.add_argument(
        "--from-onnx",
        action="store_true",
        help="no checkpoint: PyTorch's network takes the weights of --onnx itself (built as its metadata says)",
    )
    a.add_argument("--pair", required=True, help="a directory with frame1.png and frame2.png (e.g. from minnav gen-data)")
    a.add_argument("--out", required=True, help="fixture directory to write")
    a.add_argument("--onnx", help="check this ONNX file against the checkpoint on the fixture's input first")
    a.add_argument("--tolerance", type=float, default=1e-4, help="max |torch - ORT| accepted with --onnx")
    args = a.parse_args(argv)
    torch.set_num_threads(1)
    if args.from_onnx == bool(args.checkpoint):
        sys.exit("error: give either --checkpoint CK or --from-onnx (with --onnx MODEL)")
    if args.from_onnx and not args.onnx:
        sys.exit("error: --from-onnx takes the weights of --onnx MODEL: give the model")
    wrapper, ck = load_onnx(args.onnx) if args.from_onnx else load(args.checkpoint)
    try:
        f1 = read_frame(os.path.join(args.pair, "frame1.png"))[:, :, 0]
        f2 = read_frame(os.path.join(args.pair, "frame2.png"))[:, :, 0]
    except DataError as e:
        sys.exit(f"error: {e}")
    if f1.shape != f2.shape:
        sys.exit(f"error: frame1 is {f1.shape[1]}x{f1.shape[0]}, frame2 {f2.shape[1]}x{f2.shape[0]}: the pair must match")
    h, w = f1.shape
    hh, ww = h - h % MULTIPLE, w - w % MULTIPLE
    if hh == 0 or ww == 0:
        sys.exit(f"error: the pair is {w}x{h}, smaller than {MULTIPLE} px on a side")
    f1, f2 = f1[:hh, :ww], f2[:hh, :ww]
    # The model's input contract (metadata "gray/255"): gray replicated to 3 channels, / 255.
    x = np.concatenate([np.repeat(f[None], 3, axis=0) for f in (f1, f2)]).astype(np.float32)[None] / 255.0
    with torch.no_grad():
        out = wrapper(torch.from_numpy(x)).numpy()[0]
    if args.onnx:
        import onnxruntime as ort

        sess = ort.InferenceSession(args.onnx, providers=["CPUExecutionProvider"])
        got = sess.run(None, {"frames": x})[0][0]
        d = float(np.abs(got - out).max())
        if d > args.tolerance:
            sys.exit(
                f"error: {args.onnx} differs from {args.checkpoint} by {d:.3g} on this input: "
                "export the same checkpoint (export.py) before writing its fixture"
            )
        print(f"{args.onnx} matches the checkpoint on the fixture input: max |diff| {d:.3g}")
    os.makedirs(args.out, exist_ok=True)
    Image.fromarray(f1, "L").save(os.path.join(args.out, "frame1.png"))
    Image.fromarray(f2, "L").save(os.path.join(args.out, "frame2.png"))
    write_flo(os.path.join(args.out, "flow.flo"), np.stack([out[0], out[1]], axis=-1))
    write_flo(os.path.join(args.out, "sigma.flo"), np.stack([np.exp(out[2]), np.exp(out[3])], axis=-1))
    moving = os.path.join(args.out, "moving.flo")
    if out.shape[0] == 5:
        write_flo(moving, np.stack([1.0 / (1.0 + np.exp(-out[4])), out[4]], axis=-1))
    elif os.path.exists(moving):
        os.remove(moving)  # a fixture of a model without the head has none
    print(f"wrote {args.out}: {ww}x{hh} pair from {args.pair}, {'weights of ' + args.onnx if args.from_onnx else 'checkpoint'} step {ck['step']} ({ck['variant']})")


if __name__ == "__main__":
    main()
