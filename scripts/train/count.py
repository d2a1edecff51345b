"""Parameters and FLOPs of both variants at 320x240 and 640x480, and of the half variant with
each motion head (model.MOTION_HEADS: the exported model with a fifth channel).

    .venv-train/bin/python scripts/train/count.py

FLOPs = 2 x multiply-accumulates of the convolutions and transposed convolutions (bias adds,
activations, resizes and element-wise adds are left out; they are under 1 % here). Counted by
forward hooks on one batch-1 forward pass.
"""

import os
import sys

import torch
import torch.nn as nn

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from model import MOTION_HEADS, VARIANTS, build, count_params  # noqa: E402


def macs(net, w, h, motion=False):
    total = [0]

    def hook(mod, inp, out):
        k = mod.kernel_size[0] * mod.kernel_size[1]
        if isinstance(mod, nn.ConvTranspose2d):
            # each input element is spread over k outputs of every output channel
            total[0] += inp[0].numel() * (mod.out_channels // mod.groups) * k
        else:
            total[0] += out.numel() * (mod.in_channels // mod.groups) * k

    hs = [m.register_forward_hook(hook) for m in net.modules() if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
    with torch.no_grad():
        x = torch.zeros(1, 6, h, w)
        net.forward_motion(x) if motion else net(x)
    for x in hs:
        x.remove()
    return total[0]


def main():
    torch.set_num_threads(1)
    print("| variant | params | GFLOPs 320x240 | GFLOPs 640x480 |")
    print("|---|---|---|---|")
    rows = [(v, v, None) for v in VARIANTS] + [(f"half, {m} motion head", "half", m) for m in MOTION_HEADS]
    for name, v, m in rows:
        net = build(v, m or False).eval()
        g = [2 * macs(net, w, h, m is not None) / 1e9 for w, h in ((320, 240), (640, 480))]
        print(f"| {name} | {count_params(net)} ({count_params(net) / 1e6:.2f} M) | {g[0]:.2f} | {g[1]:.2f} |")


if __name__ == "__main__":
    main()
