"""The ScaR network (paper Sec. III-B, Table II): SegNet backbone + task-specific head.

Backbone: 13 conv (3x3, BN, ReLU) + 5 max-pool with indices in the encoder (VGG16 layout,
widths 64-128-256-512-512), 13 conv + 5 max-unpool with those indices in the decoder.
Head: interpolate to 10 x 10, 1 x 1 conv to one channel, BN, ReLU.

Configurations are named variants of this one code:
- ``paper``: VGG16 widths, full decoder (29.5 M parameters);
- ``w4`` / ``w8``: widths divided by 4 / 8 (real-time candidates on two CPU cores);
- ``w4-d10`` / ``w8-d10``: same widths, but the decoder stops once it is back at 10 x 10,
  the resolution the head needs (the full decoder climbs to 80 x 80 only to be interpolated
  down again, and most of its FLOPs sit in those full-resolution blocks). It keeps the
  decoder stages 5 and 4 (unpool 2->5, 5->10, six convs).
- ``w4-d10-skip`` / ``w8-d10-skip``: as ``-d10``, plus one skip connection: the encoder's
  features after its third pool (10 x 10: one position per label cell, seeing its 8 x 8 feature
  cells) are concatenated with the decoder's output and mixed by one 3 x 3 conv before the
  head. Why (issue 10): SegNet passes only pooling indices from encoder to decoder, so what
  lies inside one label cell must survive the 5 x 5 and 2 x 2 bottleneck to reach the head;
  measured, the ``-d10`` model fits its own training scenes no better than held-out ones
  (``benchmarks/scar_fit_gap.py``).

The input goes through a fixed, non-learned scaling first (log1p of the point density,
height / H_h, distance / 100 m, and per extra layer the scale in ``LAYER_SCALE``) so that
the exported ONNX model takes the raw feature maps of ``somv2v.scar.features`` and nothing
else has to know about normalisation. ``layers`` names the extra feature layers.

Heads (``head``; issue 10, finding 4: the paper's final ReLU outputs exactly 0 on many
label-positive cells, so no gradient reaches them):
- ``relu``: 1 x 1 conv, BN, ReLU (the paper's);
- ``softplus``: 1 x 1 conv, BN, softplus (never flat);
- ``linear``: 1 x 1 conv, BN, trained unclamped, clamped at 0 in ``forward`` (inference);
- ``occ-count``: two maps, an occupancy logit and a count; the count is 1 + softplus (a
  non-zero cell holds at least one scatterer) and ``forward`` outputs it where
  sigmoid(logit) >= ``occ_threshold``, else 0. Only for the count target.
``forward`` is what is exported and evaluated; ``train_output`` is what the loss sees.

80 -> 40 -> 20 -> 10 -> 5 -> 2: the fifth pool drops a row, so unpooling passes
``output_size`` explicitly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

HEADS = ("relu", "softplus", "linear", "occ-count")
# fixed input scale of each extra layer's channels (raw units -> O(1))
LAYER_SCALE = {"antennas": (1.0,), "excess": (1 / 20.0,), "occupancy": (1.0,), "cell_size": (1.0, 1.0),
               "mirror": (1.0,), "specular": (1.0,), "specular2": (1.0,), "sbr": (1.0,),
               "sbr_image": (1 / 4.0,), "sbr_low": (1 / 4.0,), "sbr_wide": (1 / 4.0,),
               "sbr_wide_rays": (1.0,), "sbr_wide_fast": (1 / 4.0,), "sbr_wide_halfrays": (1 / 4.0,),
               "sbr_wide_coarse": (1 / 4.0,), "sbr_wide_coarse_fast": (1 / 4.0,)}
VGG_STAGES = ((64, 64), (128, 128), (256, 256, 256), (512, 512, 512), (512, 512, 512))


@dataclass(frozen=True)
class SegNetConfig:
    name: str = "paper"
    width_div: int = 1
    decoder_stages: int = 5  # 5 = full SegNet decoder back to 80 x 80; 2 = stop at 10 x 10
    in_channels: int = 3
    grid: int = 80
    out_grid: int = 10
    height_scale_m: float = 8.0
    distance_scale_m: float = 100.0
    layers: tuple = ()  # extra feature layers (somv2v.scar.features.FEATURE_LAYERS), after the paper's 3
    head: str = "relu"
    occ_threshold: float = 0.5  # occ-count head: occupancy probability from which a cell is non-zero
    skip: bool = False  # the encoder's features at the label resolution join the head (the ``-skip`` variants)
    # the scaled input maps themselves, mean- and max-pooled to the label grid, join the head too (``-skip-in``):
    # a per-label-cell sum of a traced-path layer is already a detector (sbr_image alone: recall 57-65 % at 1 %
    # false alarms on held-out scenes), which the encoder's max-pools and 3 x 3 convs do not keep
    input_skip: bool = False

    def __post_init__(self):
        from somv2v.scar.features import check_layers, n_channels
        object.__setattr__(self, "layers", check_layers(self.layers))
        object.__setattr__(self, "in_channels", n_channels(self.layers))
        if self.head not in HEADS:
            from somv2v.errors import ModelError
            raise ModelError(f"unknown head {self.head!r} (have {', '.join(HEADS)})")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["layers"] = list(self.layers)
        return d



VARIANTS = {
    "paper": SegNetConfig("paper", 1, 5),
    "w4": SegNetConfig("w4", 4, 5),
    "w8": SegNetConfig("w8", 8, 5),
    "w4-d10": SegNetConfig("w4-d10", 4, 2),
    "w8-d10": SegNetConfig("w8-d10", 8, 2),
    "w4-d10-skip": SegNetConfig("w4-d10-skip", 4, 2, skip=True),
    "w8-d10-skip": SegNetConfig("w8-d10-skip", 8, 2, skip=True),
    "w8-d10-skip-in": SegNetConfig("w8-d10-skip-in", 8, 2, skip=True, input_skip=True),
}


def conv_bn_relu(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class InputScaling(nn.Module):
    """Fixed scaling of the raw feature maps (density, max height, position encoding, extra layers)."""

    def __init__(self, height_scale: float, distance_scale: float, layers=()):
        super().__init__()
        sc = [1.0, 1.0 / height_scale, 1.0 / distance_scale] + [v for x in layers for v in LAYER_SCALE[x]]
        self.register_buffer("scale", torch.tensor(sc).view(1, len(sc), 1, 1))

    def forward(self, x):
        dens = torch.log1p(torch.clamp(x[:, :1], min=0.0))
        return torch.cat([dens, x[:, 1:]], dim=1) * self.scale


class ScarSegNet(nn.Module):
    def __init__(self, config: SegNetConfig = VARIANTS["paper"]):
        super().__init__()
        self.config = config
        k = config.width_div
        stages = [tuple(max(4, c // k) for c in st) for st in VGG_STAGES]
        self.inp = InputScaling(config.height_scale_m, config.distance_scale_m, config.layers)
        enc, cin = [], config.in_channels
        for st in stages:
            layers = []
            for c in st:
                layers.append(conv_bn_relu(cin, c))
                cin = c
            enc.append(nn.Sequential(*layers))
        self.encoder = nn.ModuleList(enc)
        # Decoder stage i mirrors encoder stage 4 - i; its last conv goes to the width of the
        # stage below (SegNet), and the final stage keeps the first stage's width.
        dec = []
        for i in range(config.decoder_stages):
            e = 4 - i
            st = stages[e]
            out_last = stages[e - 1][-1] if e > 0 else stages[0][-1]
            widths = list(st[:-1]) + [out_last]
            layers, c_in = [], st[-1]
            for c in widths:
                layers.append(conv_bn_relu(c_in, c))
                c_in = c
            dec.append(nn.Sequential(*layers))
        self.decoder = nn.ModuleList(dec)
        if config.skip:
            if config.grid // 8 != config.out_grid:
                from somv2v.errors import ModelError
                raise ModelError(f"skip: the third pool's grid {config.grid // 8} is not the label grid {config.out_grid}")
            extra = 2 * config.in_channels if config.input_skip else 0
            self.skip_conv = conv_bn_relu(c_in + stages[2][-1] + extra, c_in)
        if config.head == "occ-count":
            self.head_conv = nn.Conv2d(c_in, 2, 1)  # occupancy logit, count
            self.head_bn = nn.Identity()
            with torch.no_grad():  # start at the prior of a sparse target (~2 % non-zero cells), as focal-loss
                self.head_conv.bias[0].fill_(-4.0)  # detectors do, not at 50 % everywhere
        else:
            self.head_conv = nn.Conv2d(c_in, 1, 1)
            self.head_bn = nn.BatchNorm2d(1)

    def head_raw(self, x):
        x = self.inp(x)
        scaled = x
        indices, sizes = [], []
        for k, stage in enumerate(self.encoder):
            x = stage(x)
            sizes.append(x.shape[-2:])
            x, idx = F.max_pool2d(x, 2, 2, return_indices=True)
            indices.append(idx)
            if k == 2:
                at_label = x  # 80 / 8 = 10 x 10: the label grid
        for i, stage in enumerate(self.decoder):
            e = 4 - i
            x = F.max_unpool2d(x, indices[e], 2, 2, output_size=sizes[e])
            x = stage(x)
        n = self.config.out_grid
        if x.shape[-1] != n:
            x = F.interpolate(x, size=(n, n), mode="bilinear", align_corners=False)
        if self.config.skip:
            parts = [x, at_label]
            if self.config.input_skip:
                k = self.config.grid // n
                parts += [F.avg_pool2d(scaled, k, k), F.max_pool2d(scaled, k, k)]
            x = self.skip_conv(torch.cat(parts, dim=1))
        return self.head_bn(self.head_conv(x))

    def train_output(self, x):
        """What the loss sees: [B, s, s], or [B, 2, s, s] (logit, count) for the occ-count head."""
        h, r = self.config.head, self.head_raw(x)
        if h == "relu":
            return F.relu(r)[:, 0]
        if h == "softplus":
            return F.softplus(r)[:, 0]
        if h == "linear":
            return r[:, 0]
        return torch.stack([r[:, 0], 1.0 + F.softplus(r[:, 1])], dim=1)

    def forward(self, x):
        """The prediction (what ONNX exports): [B, s, s], never negative."""
        return self.predict_from(self.train_output(x))

    def predict_from(self, y):
        """The prediction from ``train_output`` (validation computes the network once for both)."""
        h = self.config.head
        if h == "linear":
            return torch.clamp(y, min=0.0)
        if h == "occ-count":
            return y[:, 1] * (torch.sigmoid(y[:, 0]) >= self.config.occ_threshold).to(y.dtype)
        return y


def variant_config(name: str, layers=(), head: str = "relu", occ_threshold: float = 0.5) -> SegNetConfig:
    """A named variant with extra input layers and another head."""
    import dataclasses
    if name not in VARIANTS:
        from somv2v.errors import ModelError
        raise ModelError(f"unknown ScaR configuration {name!r} (have {', '.join(VARIANTS)})")
    return dataclasses.replace(VARIANTS[name], layers=tuple(layers), head=head, occ_threshold=occ_threshold)


def build(name_or_config) -> ScarSegNet:
    if isinstance(name_or_config, SegNetConfig):
        return ScarSegNet(name_or_config)
    if isinstance(name_or_config, dict):
        return ScarSegNet(SegNetConfig(**{**name_or_config, "layers": tuple(name_or_config.get("layers", ()))}))
    if name_or_config not in VARIANTS:
        from somv2v.errors import ModelError
        raise ModelError(f"unknown ScaR configuration {name_or_config!r} (have {', '.join(VARIANTS)})")
    return ScarSegNet(VARIANTS[name_or_config])


def n_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def count_macs(model: ScarSegNet) -> int:
    """Multiply-accumulates of one forward pass on one link (convolutions only)."""
    macs = 0

    def hook(mod, inp, out):
        nonlocal macs
        macs += out.numel() // out.shape[0] * mod.in_channels * mod.kernel_size[0] * mod.kernel_size[1] // mod.groups

    hs = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, nn.Conv2d)]
    model.eval()
    with torch.no_grad():
        model(torch.zeros(1, model.config.in_channels, model.config.grid, model.config.grid))
    for h in hs:
        h.remove()
    return macs
