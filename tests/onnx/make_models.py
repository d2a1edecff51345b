"""Tiny ONNX models for tests/onnx_flow.rs, written with the `onnx` package (opset 17, IR 8,
what ONNX Runtime 1.17 loads). Each computes a known function of its input, so the Rust side's
normalisation, channel order, padding and cropping, metadata reading and its refusal of NaN or
wrongly shaped outputs can be checked exactly.

Usage: make_models.py OUT_DIR
"""
import math
import os
import sys

import onnx
from onnx import TensorProto, helper

OPSET = 17
IR_VERSION = 8
LAYOUT = "flow_x,flow_y,log_sigma_x,log_sigma_y"


def const(name, value):
    return helper.make_node("Constant", [], [name], value=helper.make_tensor(name + "_v", TensorProto.FLOAT, [], [value]))


def save(path, nodes, in_channels, out_shape, metadata):
    x = helper.make_tensor_value_info("frames", TensorProto.FLOAT, [1, in_channels, "height", "width"])
    y = helper.make_tensor_value_info("flow", TensorProto.FLOAT, out_shape)
    graph = helper.make_graph(nodes, "test", [x], [y])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="minnav-tests")
    model.ir_version = IR_VERSION
    for k, v in metadata.items():
        helper.set_model_props(model, {**{p.key: p.value for p in model.metadata_props}, k: v})
    onnx.checker.check_model(model)
    onnx.save(model, path)


def six_channel(flow_x_extra=None, log_sx=0.0, log_sy=math.log(2.0), channels=4, pool=False):
    """flow_x = 1.5 + 100 (c1 - c0) + 100 (c5 - c3)  (1.5 when the gray frame is replicated),
    flow_y = 10 (c3 - c0)  (frame 2 minus frame 1), log sigma constants."""
    split = [f"c{i}" for i in range(6)]
    n = [
        helper.make_node("Split", ["frames"], split, axis=1),
        const("k100", 100.0),
        const("k10", 10.0),
        const("k0", 0.0),
        const("k15", 1.5),
        const("lsx", log_sx),
        const("lsy", log_sy),
        helper.make_node("Sub", ["c1", "c0"], ["d10"]),
        helper.make_node("Sub", ["c5", "c3"], ["d53"]),
        helper.make_node("Add", ["d10", "d53"], ["drep"]),
        helper.make_node("Mul", ["drep", "k100"], ["drep100"]),
        helper.make_node("Add", ["drep100", "k15"], ["fx"]),
        helper.make_node("Sub", ["c3", "c0"], ["d30"]),
        helper.make_node("Mul", ["d30", "k10"], ["fy"]),
        helper.make_node("Mul", ["c0", "k0"], ["zero"]),
        helper.make_node("Add", ["zero", "lsx"], ["sx"]),
        helper.make_node("Add", ["zero", "lsy"], ["sy"]),
    ]
    if flow_x_extra is not None:
        n += [const("kx", flow_x_extra), helper.make_node("Mul", ["fx", "kx"], ["fx2"])]
        fx = "fx2"
    else:
        fx = "fx"
    outs = [fx, "fy", "sx", "sy"][:channels]
    if pool:
        n.append(helper.make_node("Concat", outs, ["full"], axis=1))
        n.append(helper.make_node("AveragePool", ["full"], ["flow"], kernel_shape=[2, 2], strides=[2, 2]))
    else:
        n.append(helper.make_node("Concat", outs, ["flow"], axis=1))
    return n


def main(out):
    os.makedirs(out, exist_ok=True)
    meta = {"minnav.input_normalisation": "gray/255", "minnav.output_layout": LAYOUT}
    hw = [1, 4, "height", "width"]
    save(f"{out}/affine.onnx", six_channel(), 6, hw, meta)
    # Same, read as RGB with plain (not log) sigma channels: sigma_x = 0.5, sigma_y = 3.
    save(
        f"{out}/rgb_sigma.onnx",
        six_channel(log_sx=0.5, log_sy=3.0),
        6,
        hw,
        {"minnav.input_normalisation": "rgb/255", "minnav.output_layout": "flow_x,flow_y,sigma_x,sigma_y"},
    )
    # One channel per frame: flow_x = 10 (frame2 - frame1), the rest 0.
    n = [
        helper.make_node("Split", ["frames"], ["a", "b"], axis=1),
        const("k10", 10.0),
        const("k0", 0.0),
        helper.make_node("Sub", ["b", "a"], ["d"]),
        helper.make_node("Mul", ["d", "k10"], ["fx"]),
        helper.make_node("Mul", ["a", "k0"], ["z"]),
        helper.make_node("Concat", ["fx", "z", "z", "z"], ["flow"], axis=1),
    ]
    save(f"{out}/gray2.onnx", n, 2, hw, meta)
    save(f"{out}/nan.onnx", six_channel(flow_x_extra=float("nan")), 6, hw, meta)
    save(f"{out}/huge_sigma.onnx", six_channel(log_sx=200.0), 6, hw, meta)
    save(f"{out}/three_declared.onnx", six_channel(channels=3), 6, [1, 3, "height", "width"], meta)
    # Three channels that shape inference cannot see: min(H, 3) channels of the four, so the
    # model loads and the inference-time check has to catch it.
    n = six_channel()
    n[-1].output[0] = "four"
    i64 = lambda name, v: helper.make_node("Constant", [], [name], value=helper.make_tensor(name + "_v", TensorProto.INT64, [1], [v]))
    n += [
        helper.make_node("Shape", ["frames"], ["shape"]),
        i64("s2", 2),
        i64("s3", 3),
        i64("s0", 0),
        i64("ax1", 1),
        helper.make_node("Slice", ["shape", "s2", "s3"], ["hh"]),
        helper.make_node("Min", ["hh", "s3"], ["ends"]),
        helper.make_node("Slice", ["four", "s0", "ends", "ax1"], ["flow"]),
    ]
    save(f"{out}/three_dynamic.onnx", n, 6, [1, "c", "height", "width"], meta)
    save(f"{out}/half_res.onnx", six_channel(pool=True), 6, [1, 4, "h2", "w2"], meta)
    save(f"{out}/no_metadata.onnx", six_channel(), 6, hw, {})
    save(
        f"{out}/bad_layout.onnx",
        six_channel(),
        6,
        hw,
        {"minnav.input_normalisation": "gray/255", "minnav.output_layout": "flow_x,flow_y"},
    )
    save(
        f"{out}/pad64.onnx",
        six_channel(),
        6,
        hw,
        {**meta, "minnav.size_multiple": "64"},
    )


if __name__ == "__main__":
    main(sys.argv[1])
