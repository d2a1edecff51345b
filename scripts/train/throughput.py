"""Training throughput (samples/s) of a variant on random data, as train.py steps it.

    .venv-train/bin/python scripts/train/throughput.py --variant half --width 256 --height 192 --threads 1

Times --steps Adam steps (forward, Eq. 1 loss over five levels, backward) after --warmup steps.
The machine's other load counts in: run it on an idle machine for a clean figure.
"""

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from loss import multiscale_loss  # noqa: E402
from model import VARIANTS, build  # noqa: E402


def main():
    a = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("--variant", choices=sorted(VARIANTS), default="half")
    a.add_argument("--width", type=int, default=256)
    a.add_argument("--height", type=int, default=192)
    a.add_argument("--batch", type=int, default=8)
    a.add_argument("--threads", type=int, default=1)
    a.add_argument("--steps", type=int, default=10)
    a.add_argument("--warmup", type=int, default=2)
    args = a.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    net = build(args.variant).to(memory_format=torch.channels_last)  # as train.py
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    x = torch.rand(args.batch, 6, args.height, args.width).contiguous(memory_format=torch.channels_last)
    q = torch.randn(args.batch, 2, args.height, args.width) * 5
    for i in range(args.warmup + args.steps):
        if i == args.warmup:
            t0 = time.perf_counter()
        loss, _ = multiscale_loss(net(x), q)
        opt.zero_grad()
        loss.backward()
        opt.step()
    dt = time.perf_counter() - t0
    print(
        f"{args.variant} {args.width}x{args.height} batch {args.batch}, {args.threads} thread(s): "
        f"{args.steps * args.batch / dt:.1f} samples/s over {args.steps} steps"
    )


if __name__ == "__main__":
    main()
