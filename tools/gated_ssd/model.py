"""The PyTorch model whose `state_dict()` is gated-ssd's weights format.

Built from torchvision's own parts, so anyone who trains with torchvision can deploy with the
engine by saving the state dict with `safetensors.torch.save_file`.

    model = build("efficientnet_b0", num_classes=2, gate_width=256)
    logits = model.gate(model.backbone.taps(x)[-1])      # [N, 2], index 1 = person present

An optional early gate (`early_width > 0`, tensors `gate_early.*`) has the same form on the
features.5 tap: `model.gate_early(taps[1])`. A frame it rejects skips features.6..8 as well.

Tensor names, shapes and layer order here are the contract with `src/weights.rs`.
"""
import math
from collections import OrderedDict

import torch.nn as nn
import torchvision
from torchvision.models.detection.anchor_utils import DefaultBoxGenerator
from torchvision.models.detection.ssd import SSD

IMAGE_MEAN = [0.485, 0.456, 0.406]
IMAGE_STD = [0.229, 0.224, 0.225]
ARCHS = ("efficientnet_b0", "efficientnet_lite0")


class EffB0Features(nn.Module):  # becomes model.backbone
    def __init__(self, features=None):
        super().__init__()
        self.features = features if features is not None else torchvision.models.efficientnet_b0().features

        def extra(cin, mid, cout, s, p):
            return nn.Sequential(nn.Conv2d(cin, mid, 1), nn.ReLU(inplace=True),
                                 nn.Conv2d(mid, cout, 3, stride=s, padding=p), nn.ReLU(inplace=True))

        self.extra = nn.ModuleList([extra(1280, 256, 512, 2, 1), extra(512, 128, 256, 2, 1),
                                    extra(256, 128, 256, 1, 0)])

    def taps(self, x):  # outputs of features.3 (40x38x38), .5 (112x19x19), .8 (1280x10x10)
        out = []
        for i, f in enumerate(self.features):
            x = f(x)
            if i in (3, 5, 8):
                out.append(x)
        return out

    def extras(self, taps):  # + 512x5x5, 256x3x3, 256x1x1
        out, x = list(taps), taps[-1]
        for e in self.extra:
            x = e(x)
            out.append(x)
        return out

    def forward(self, x):
        return OrderedDict((str(i), v) for i, v in enumerate(self.extras(self.taps(x))))


class Gate(nn.Module):  # logits [N, 2]; index 1 = "a person is in this frame"
    def __init__(self, cin=1280, width=256):
        super().__init__()
        self.conv = nn.Conv2d(cin, width, 1)
        self.fc = nn.Linear(width, 2)

    def forward(self, x):
        return self.fc(nn.functional.silu(self.conv(x)).mean((2, 3)))


def anchor_generator():
    return DefaultBoxGenerator([[2], [2, 3], [2, 3], [2, 3], [2], [2]],
                               scales=[0.07, 0.15, 0.33, 0.51, 0.69, 0.87, 1.05],
                               steps=[8, 16, 32, 64, 100, 300])


# ---------------------------------------------------------------------------------------------
# efficientnet_lite0 (see LITE0.md, which is the engine's spec for it)
#
# Same tensor names as torchvision's efficientnet features (`features.{i}.{j}.block.{k}.{0|1}`)
# but without squeeze-excitation modules, ReLU6 instead of SiLU, BatchNorm eps 1e-3, and
# TensorFlow "SAME" padding on every backbone conv:
#     out = ceil(H / s)
#     pad_total = max((out - 1) * s + k - H, 0)        (per axis, dilation 1)
#     pad_top = pad_total // 2, pad_bottom = pad_total - pad_top      (same for left/right)
# For stride 1 and odd k this is the symmetric k // 2; for stride 2 it can be asymmetric
# (e.g. k=3 on an even H: top/left 0, bottom/right 1). Zero padding.
# ---------------------------------------------------------------------------------------------
LITE_BN_EPS = 1e-3
# (expand_ratio, kernel, stride, in_ch, out_ch, repeats) for features.1 .. features.7
LITE0_STAGES = [(1, 3, 1, 32, 16, 1), (6, 3, 2, 16, 24, 2), (6, 5, 2, 24, 40, 2),
                (6, 3, 2, 40, 80, 3), (6, 5, 1, 80, 112, 3), (6, 5, 2, 112, 192, 4),
                (6, 3, 1, 192, 320, 1)]


class SameConv2d(nn.Conv2d):
    """nn.Conv2d with TensorFlow 'SAME' padding computed from the input size at run time."""

    def __init__(self, cin, cout, k, stride=1, groups=1, bias=False):
        super().__init__(cin, cout, k, stride=stride, padding=0, groups=groups, bias=bias)

    def forward(self, x):
        ih, iw = x.shape[-2:]
        (kh, kw), (sh, sw) = self.kernel_size, self.stride
        ph = max((math.ceil(ih / sh) - 1) * sh + kh - ih, 0)
        pw = max((math.ceil(iw / sw) - 1) * sw + kw - iw, 0)
        if ph or pw:
            x = nn.functional.pad(x, [pw // 2, pw - pw // 2, ph // 2, ph - ph // 2])
        return super().forward(x)


def _lite_cna(cin, cout, k, stride=1, groups=1, act=True):  # names: .0 conv, .1 bn, (.2 act)
    layers = [SameConv2d(cin, cout, k, stride, groups), nn.BatchNorm2d(cout, eps=LITE_BN_EPS)]
    if act:
        layers.append(nn.ReLU6(inplace=True))
    return nn.Sequential(*layers)


class LiteMBConv(nn.Module):
    def __init__(self, expand, k, stride, cin, cout):
        super().__init__()
        mid = cin * expand
        layers = [] if expand == 1 else [_lite_cna(cin, mid, 1)]
        layers += [_lite_cna(mid, mid, k, stride, groups=mid), _lite_cna(mid, cout, 1, act=False)]
        self.block = nn.Sequential(*layers)
        self.use_res_connect = stride == 1 and cin == cout

    def forward(self, x):
        y = self.block(x)
        return x + y if self.use_res_connect else y


def lite0_features():
    feats = [_lite_cna(3, 32, 3, 2)]
    for e, k, s, cin, cout, n in LITE0_STAGES:
        feats.append(nn.Sequential(*[LiteMBConv(e, k, s if j == 0 else 1, cin if j == 0 else cout, cout)
                                     for j in range(n)]))
    feats.append(_lite_cna(320, 1280, 1))
    return nn.Sequential(*feats)


EARLY_TAP_CHANNELS = 112  # features.5 of both archs


def widths(sd):
    """build()'s gate widths from a state dict: the gate's, and the early gate's (0: none)."""
    early = sd.get("gate_early.conv.weight")
    return dict(gate_width=sd["gate.conv.weight"].shape[0], early_width=0 if early is None else early.shape[0])


def build(arch="efficientnet_b0", num_classes=2, gate_width=256, early_width=0):
    if arch not in ARCHS:
        raise ValueError(f"unknown arch {arch!r}; known: {ARCHS}")
    feats = lite0_features() if arch == "efficientnet_lite0" else None
    m = SSD(EffB0Features(feats), anchor_generator(), (300, 300), num_classes,
            image_mean=IMAGE_MEAN, image_std=IMAGE_STD)
    m.gate = Gate(1280, gate_width)
    if early_width:
        m.gate_early = Gate(EARLY_TAP_CHANNELS, early_width)
    return m
