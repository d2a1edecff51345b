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

Optionally (`build(variant, motion=True)`) a motion head (MotionHead) reads the decoder's features
at 1/8 and 1/4 and the 1/4 estimate and predicts, per pixel, the logit that it lies on an object
that moves on its own (`motion="wide"`: WideMotionHead, with the features from 1/16 to 1/2 and a
global context; `motion="warp"`: WarpMotionHead, that and the photometric residual of the flow;
`motion="twin"`: TwinMotionHead, the wide head over a trainable twin of the encoder). The
exported model then has a fifth output channel (export.py). It is
trained on the generator's moving.png masks with the flow network frozen (train.py --motion), so
the flow and its sigma are those of the model it starts from: the paper's sigma, trained by Eq. 1
to the flow's error, is as high on the scene's hard static pixels as on a thrown object
(models/MODEL_CARD.md, "A hinge on sigma at the thrown objects"), and the head is a separate
answer to the detector's question.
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


def init_motion_head(head):
    """Kaiming for the hidden convolutions; the output `head.out` near 0 with a bias for a prior of
    about 1 % (few pixels move on their own)."""
    for m in head.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, a=0.1, nonlinearity="leaky_relu")
            nn.init.zeros_(m.bias)
    nn.init.normal_(head.out.weight, std=1e-3)
    nn.init.constant_(head.out.bias, -4.6)


class MotionHead(nn.Module):
    """Logit of "on an object that moves on its own" at 1/4 resolution, from the decoder's
    features at 1/8 (c3 channels) and 1/4 (c2) and the 1/4 estimate (4 channels).
    Every head has `SCALE` (its logit's resolution is 1/SCALE) and `run(x, out, feats)`, which
    reads what it needs of the network's input, level estimates and decoder features."""

    SCALE = 4.0

    def __init__(self, c4, c3, c2, c1, width=32):
        super().__init__()
        self.coarse = conv(c3, width)
        self.fuse = conv(width + c2 + 4, width)
        self.wide = nn.Sequential(nn.Conv2d(width, width, 3, padding=2, dilation=2), nn.LeakyReLU(0.1, inplace=True))
        self.out = nn.Conv2d(width, 1, 3, padding=1)
        init_motion_head(self)

    def run(self, x, out, feats):
        return self(feats[1], feats[2], out[2])

    def forward(self, f8, f4, p4):
        g = up2(self.coarse(f8))
        g = self.fuse(torch.cat([g, f4, p4], dim=1))
        return self.out(self.wide(g))


class WideMotionHead(nn.Module):
    """The motion head with context (`--motion-head wide`): a small decoder over the frozen
    network's features at 1/16, 1/8, 1/4 and 1/2, with two dilated convolutions and a global
    context (the 1/4 map's mean, broadcast) at 1/4 and the 1/4 and 1/2 estimates. Logit at 1/2.
    Why: whether a pixel moves on its own is whether its flow disagrees with the camera's motion,
    which the whole view shows; the small head sees about 40 px around a pixel and a thrown ball
    at 1/4 is a few cells.
    `extra`: channels of further maps at 1/4 and 1/2 (WarpMotionHead's photometric residual)."""

    SCALE = 2.0

    def __init__(self, c4, c3, c2, c1, width=48, fine=16, extra=0):
        super().__init__()
        self.c16 = conv(c4, width)
        self.c8 = conv(width + c3, width)
        self.c4 = conv(width + c2 + 4 + extra, width)
        self.wide = nn.Sequential(
            nn.Conv2d(width, width, 3, padding=2, dilation=2),
            nn.LeakyReLU(0.1, inplace=True),
            nn.Conv2d(width, width, 3, padding=4, dilation=4),
            nn.LeakyReLU(0.1, inplace=True),
        )
        self.context = nn.Conv2d(width, width, 1)
        self.c2 = conv(width + c1 + 4 + extra, fine)
        self.out = nn.Conv2d(fine, 1, 3, padding=1)
        init_motion_head(self)

    def run(self, x, out, feats):
        return self(feats[0], feats[1], feats[2], out[2], feats[3], out[3])

    def forward(self, f16, f8, f4, p4, f2, p2, e4=(), e2=()):
        g = self.c8(torch.cat([up2(self.c16(f16)), f8], dim=1))
        g = self.wide(self.c4(torch.cat([up2(g), f4, p4, *e4], dim=1)))
        g = g + F.leaky_relu(self.context(g.mean(dim=(2, 3), keepdim=True)), 0.1)
        g = self.c2(torch.cat([up2(g), f2, p2, *e2], dim=1))
        return self.out(g)


def warp_residual(x, flow):
    """|frame1 - frame2 sampled at x + flow| (N x 1 x H x W) from the first channel of each
    frame of `x` (N x 6 x H x W in 0..1) and `flow` (N x 2 x H x W, input pixels): where the
    flow is right, small; on a thrown ball whose flow follows what lies behind it, the ball
    against the background."""
    n, _, h, w = x.shape
    ys = torch.arange(h, dtype=x.dtype, device=x.device).view(1, h, 1).expand(n, h, w)
    xs = torch.arange(w, dtype=x.dtype, device=x.device).view(1, 1, w).expand(n, h, w)
    gx = (xs + flow[:, 0] + 0.5) * (2.0 / w) - 1.0
    gy = (ys + flow[:, 1] + 0.5) * (2.0 / h) - 1.0
    grid = torch.stack([gx, gy], dim=-1)
    b = F.grid_sample(x[:, 3:4], grid, mode="bilinear", padding_mode="border", align_corners=False)
    return (x[:, 0:1] - b).abs()


class WarpMotionHead(WideMotionHead):
    """The wide head (`--motion-head warp`) that also reads the photometric residual of the
    network's own flow (`warp_residual`), averaged to 1/4 and 1/2. Why: on a thrown ball the
    frozen network's flow follows the background, which its features then describe; the
    residual says the flow is wrong there, and the head's context tells a ball from the thin
    strips that occlusion leaves at depth edges."""

    def __init__(self, c4, c3, c2, c1):
        super().__init__(c4, c3, c2, c1, extra=1)

    def run(self, x, out, feats):
        with torch.no_grad():
            r = warp_residual(x, out[4][:, :2])
        e4, e2 = (F.avg_pool2d(r, 4),), (F.avg_pool2d(r, 2),)
        return self(feats[0], feats[1], feats[2], out[2], feats[3], out[3], e4, e2)


def encoder(cin, c1, c2, c3, c4):
    """The flow network's encoder: its stages to 1/2, 1/4, 1/8 and 1/16, from `cin` input channels."""
    return (
        nn.Sequential(conv(cin, c1, 7, 2), conv(c1, c1)),
        nn.Sequential(conv(c1, c2, 5, 2), ResBlock(c2)),
        nn.Sequential(conv(c2, c3, 3, 2), ResBlock(c3)),
        nn.Sequential(conv(c3, c4, 3, 2), ResBlock(c4)),
    )


def encode(stages, x):
    """Each stage's output, finest first: 1/2, 1/4, 1/8, 1/16."""
    out = []
    for stage in stages:
        x = stage(x)
        out.append(x)
    return out


class TwinMotionHead(WideMotionHead):
    """The wide head over features of its own (`--motion-head twin`): a trainable twin of the
    flow network's encoder, started from its weights (`copy_encoder`), reads the two frames and
    the photometric residual of the network's flow (a seventh input channel, its weights started
    at 0), and the wide head's decoder reads the twin's maps at 1/16 to 1/2 with the flow's 1/4
    and 1/2 estimates and the residual. Why: with the flow network frozen, its features describe
    the flow it gives a thrown ball, which follows what lies behind it; no head on them was sure
    of most of a near ball (models/MODEL_CARD.md, "A wider motion head"). The twin learns what
    tells the ball apart, and the flow stays the shipped network's to the bit."""

    def __init__(self, c4, c3, c2, c1):
        super().__init__(c4, c3, c2, c1, extra=1)
        self.enc1, self.enc2, self.enc3, self.enc4 = encoder(7, c1, c2, c3, c4)

    @torch.no_grad()
    def copy_encoder(self, net):
        """Start the twin at the flow network `net`'s encoder; the residual's input weights at 0."""
        for name in ("enc1", "enc2", "enc3", "enc4"):
            mine, theirs = getattr(self, name).state_dict(), getattr(net, name).state_dict()
            for k, v in theirs.items():
                if k == "0.0.weight" and name == "enc1":
                    mine[k][:, :6].copy_(v)
                    mine[k][:, 6:].zero_()
                else:
                    mine[k].copy_(v)
            getattr(self, name).load_state_dict(mine)

    def run(self, x, out, feats):
        with torch.no_grad():
            r = warp_residual(x, out[4][:, :2])
        e1, e2, e3, e4 = encode((self.enc1, self.enc2, self.enc3, self.enc4), torch.cat([x - 0.5, r], dim=1))
        return self(e4, e3, e2, out[2], e1, out[3], (F.avg_pool2d(r, 4),), (F.avg_pool2d(r, 2),))


# `--motion-head` names and their classes, each built from the channels at 1/16, 1/8, 1/4 and 1/2.
MOTION_HEAD_CLASSES = {"small": MotionHead, "wide": WideMotionHead, "warp": WarpMotionHead, "twin": TwinMotionHead}
MOTION_HEADS = tuple(MOTION_HEAD_CLASSES)


def motion_head_kind(motion):
    """A key of MOTION_HEAD_CLASSES, or None for no head, from a `build` argument: False or None,
    True (the small head, as checkpoints before --motion-head record it) or a name."""
    if motion is None or motion is False:
        return None
    if motion is True:
        return "small"
    if motion not in MOTION_HEADS:
        raise ValueError(f"unknown motion head {motion!r}: use one of {', '.join(MOTION_HEADS)}")
    return motion


def checkpoint_motion(ck_args):
    """The `build` motion argument of a checkpoint from its recorded train.py arguments."""
    if not ck_args.get("motion"):
        return False
    return ck_args.get("motion_head") or "small"


class MinNavFlowNet(nn.Module):
    def __init__(self, width=1.0, motion=False):
        super().__init__()
        c0, c1, c2, c3, c4 = [max(4, int(round(c * width))) for c in FULL_CHANNELS]
        self.channels = (c0, c1, c2, c3, c4)
        # Encoder.
        self.enc1, self.enc2, self.enc3, self.enc4 = encoder(6, c1, c2, c3, c4)  # 1/2 .. 1/16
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
        # Built after the flow network's own initialisation, so that a network with the head
        # starts with the same flow weights as one without for the same seed.
        self.motion_kind = motion_head_kind(motion)
        self.motion = MOTION_HEAD_CLASSES[self.motion_kind](c4, c3, c2, c1) if self.motion_kind else None

    def forward(self, x, features=False):
        """x: N x 6 x H x W in 0..1. Returns the five level estimates, coarsest first, each
        N x 4 x h x w (flow_x, flow_y in pixels of that level, U_x, U_y raw); with `features`,
        also the decoder's features at each level, coarsest first."""
        h, w = x.shape[-2:]
        if not torch.jit.is_tracing() and (h % SIZE_MULTIPLE or w % SIZE_MULTIPLE):
            raise ValueError(
                f"input {w}x{h} is not a multiple of {SIZE_MULTIPLE}: pad or crop the frames "
                f"to a multiple of {SIZE_MULTIPLE} in both dimensions"
            )
        x0 = x - 0.5
        e1, e2, e3, e4 = encode((self.enc1, self.enc2, self.enc3, self.enc4), x0)
        f = self.dec4(e4)
        p = self.head1(f)
        out, feats = [p], [f]
        for up, fuse, head, skip in zip(self.up, self.fuse, self.head, (e3, e2, e1, x0)):
            f = up(f)
            prev = upsample_estimate(p)
            f = fuse(torch.cat([f, skip, prev], dim=1))
            p = prev + head(f)
            out.append(p)
            feats.append(f)
        return (out, feats) if features else out

    def forward_motion(self, x, freeze_flow=False):
        """The level estimates (as `forward`) and the motion head's logit at the input's
        resolution, N x 1 x H x W (bilinear from 1/4). `freeze_flow`: no gradient reaches the
        flow network."""
        if self.motion is None:
            raise ValueError("this network has no motion head: build it with motion=True")
        with torch.set_grad_enabled(torch.is_grad_enabled() and not freeze_flow):
            out, feats = self.forward(x, features=True)
        logit = self.motion.run(x, out, feats)
        return out, F.interpolate(logit, scale_factor=self.motion.SCALE, mode="bilinear", align_corners=False)


def build(variant, motion=False):
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}: use one of {', '.join(VARIANTS)}")
    return MinNavFlowNet(VARIANTS[variant], motion)


class ExportWrapper(nn.Module):
    """The deployed model: the finest level only, N x 4 x H x W =
    (flow_x, flow_y, log_sigma_x, log_sigma_y), flow in input pixels, log_sigma = log(softplus(U) + 1e-3);
    with a motion head N x 5 x H x W, the fifth channel the head's logit (moving_logit)."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, x):
        if self.net.motion is not None:
            out, logit = self.net.forward_motion(x)
            p = out[-1]
        else:
            p, logit = self.net(x)[-1], None
        log_sigma = torch.log(F.softplus(p[:, 2:]) + SIGMA_EPS)
        parts = [p[:, :2], log_sigma] + ([] if logit is None else [logit])
        return torch.cat(parts, dim=1)


def count_params(net):
    return sum(p.numel() for p in net.parameters())
