"""MinNav's flow + uncertainty network (paper Sec. II-B, Fig. 2, Eqs. 1-2).

Fully convolutional encoder-decoder. Input: two frames stacked, N x 6 x H x W (frame1's three
channels, then frame2's), each channel an 8-bit value divided by 255 (grayscale frames are
replicated to three channels). H and W must be multiples of 16 (SIZE_MULTIPLE).

Five levels, coarse to fine, at 1/16, 1/8, 1/4, 1/2 and 1/1 of the input size. Level l predicts
a 4-channel increment D_l = (dflow_x, dflow_y, dU_x, dU_y) and the output is (paper Eq. 2)

    P_1 = D_1,    P_l = R(P_{l-1}) + D_l

where R is bilinear resizing by 2 with the flow channels multiplied by 2 (a displacement of one
pixel at a level is two pixels at the next) and the uncertainty channels resized unscaled. Flow is
in pixels of the level's own resolution. U is the raw uncertainty logit of the paper's loss:
sigma = softplus(U) + 1e-3 (loss.py); the exported model outputs log(sigma) (export.py).

Each decoder level sees the upsampled coarser features, the encoder features of its resolution
(skip connection) and the upsampled coarser estimate R(P_{l-1}), so it only has to correct that
estimate. Widths scale with `width` ("full" = 1.0, 2.70 M parameters; "half" = 0.5, 0.68 M:
scripts/train/count.py). The design follows the multi-scale residual encoder-decoder family of
EdgeFlowNet; the code is our own. LeakyReLU(0.1), no normalisation layers.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F

SIZE_MULTIPLE = 16
LEVELS = 5
# Channels at 1/1, 1/2, 1/4, 1/8, 1/16 for width 1.0.
FULL_CHANNELS = (16, 32, 64, 128, 224)
VARIANTS = {"full": 1.0, "half": 0.5}
SIGMA_EPS = 1e-3


def conv(cin, cout, k=3, stride=1, act=True):
    layers = [nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2)]
    if act:
        layers.append(nn.LeakyReLU(0.1, inplace=True))
    return nn.Sequential(*layers)


class ResBlock(nn.Module):
    """Two 3x3 convolutions with an identity shortcut."""

    def __init__(self, ch):
        super().__init__()
        self.c1 = nn.Conv2d(ch, ch, 3, padding=1)
        self.c2 = nn.Conv2d(ch, ch, 3, padding=1)
        self.act = nn.LeakyReLU(0.1, inplace=True)

    def forward(self, x):
        y = self.act(self.c1(x))
        y = self.c2(y)
        return self.act(x + y)


def up2(x):
    return F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=False)


def upsample_estimate(p):
    """R(P): bilinear x2; flow channels scaled by 2, uncertainty channels unscaled."""
    u = up2(p)
    return torch.cat([u[:, :2] * 2.0, u[:, 2:]], dim=1)


class MinNavFlowNet(nn.Module):
    def __init__(self, width=1.0):
        super().__init__()
        c0, c1, c2, c3, c4 = [max(4, int(round(c * width))) for c in FULL_CHANNELS]
        self.channels = (c0, c1, c2, c3, c4)
        # Encoder.
        self.enc1 = nn.Sequential(conv(6, c1, 7, 2), conv(c1, c1))  # 1/2
        self.enc2 = nn.Sequential(conv(c1, c2, 5, 2), ResBlock(c2))  # 1/4
        self.enc3 = nn.Sequential(conv(c2, c3, 3, 2), ResBlock(c3))  # 1/8
        self.enc4 = nn.Sequential(conv(c3, c4, 3, 2), ResBlock(c4))  # 1/16
        # Level 1 (1/16).
        self.dec4 = conv(c4, c4)
        self.head1 = nn.Conv2d(c4, 4, 3, padding=1)
        # Levels 2..5: transposed conv up, fuse with skip + coarser estimate, predict increment.
        self.up = nn.ModuleList()
        self.fuse = nn.ModuleList()
        self.head = nn.ModuleList()
        finer = [(c4, c3, c3), (c3, c2, c2), (c2, c1, c1), (c1, c0, 6)]  # (in, out, skip channels)
        for cin, cout, cskip in finer:
            self.up.append(
                nn.Sequential(
                    nn.ConvTranspose2d(cin, cout, 2, stride=2),
                    nn.LeakyReLU(0.1, inplace=True),
                )
            )
            self.fuse.append(conv(cout + cskip + 4, cout))
            self.head.append(nn.Conv2d(cout, 4, 3, padding=1))
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
                nn.init.kaiming_normal_(m.weight, a=0.1, nonlinearity="leaky_relu")
                nn.init.zeros_(m.bias)
        # Heads start small: the first estimates are near zero flow and sigma ~ softplus(0).
        for h in [self.head1, *self.head]:
            nn.init.normal_(h.weight, std=1e-3)
            nn.init.zeros_(h.bias)

    def forward(self, x):
        """x: N x 6 x H x W in 0..1. Returns the five level estimates, coarsest first, each
        N x 4 x h x w (flow_x, flow_y in pixels of that level, U_x, U_y raw)."""
        h, w = x.shape[-2:]
        if not torch.jit.is_tracing() and (h % SIZE_MULTIPLE or w % SIZE_MULTIPLE):
            raise ValueError(
                f"input {w}x{h} is not a multiple of {SIZE_MULTIPLE}: pad or crop the frames "
                f"to a multiple of {SIZE_MULTIPLE} in both dimensions"
            )
        x0 = x - 0.5
        e1 = self.enc1(x0)
        e2 = self.enc2(e1)
        e3 = self.enc3(e2)
        e4 = self.enc4(e3)
        f = self.dec4(e4)
        p = self.head1(f)
        out = [p]
        for up, fuse, head, skip in zip(self.up, self.fuse, self.head, (e3, e2, e1, x0)):
            f = up(f)
            prev = upsample_estimate(p)
            f = fuse(torch.cat([f, skip, prev], dim=1))
            p = prev + head(f)
            out.append(p)
        return out


def build(variant):
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}: use one of {', '.join(VARIANTS)}")
    return MinNavFlowNet(VARIANTS[variant])


class ExportWrapper(nn.Module):
    """The deployed model: the finest level only, N x 4 x H x W =
    (flow_x, flow_y, log_sigma_x, log_sigma_y), flow in input pixels, log_sigma = log(softplus(U) + 1e-3)."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, x):
        p = self.net(x)[-1]
        log_sigma = torch.log(F.softplus(p[:, 2:]) + SIGMA_EPS)
        return torch.cat([p[:, :2], log_sigma], dim=1)


def count_params(net):
    return sum(p.numel() for p in net.parameters())
