"""Shared helpers: model construction from the ImageNet Lite0 checkpoint, preprocessing, and the
gated inference path (same computation as the engine)."""
import os
import sys

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from gated_ssd.model import IMAGE_MEAN, IMAGE_STD, build, widths  # noqa: E402
from lite0_ckpt import convert, load_raw  # noqa: E402

SCRATCH = os.environ.get("TRAIN_SCRATCH", "/work/scratch/train")
MEAN = torch.tensor(IMAGE_MEAN)[:, None, None]
STD = torch.tensor(IMAGE_STD)[:, None, None]


def fold_tf_norm(sd, prefix="backbone.features.0."):
    """The checkpoint expects (255x-127)/128; fold that into the stem so the model takes ImageNet
    mean/std input: x_tf = a*x_in + b per channel (exact away from the zero-padded border)."""
    a = 255 * torch.tensor(IMAGE_STD) / 128
    b = (255 * torch.tensor(IMAGE_MEAN) - 127) / 128
    w = sd[prefix + "0.weight"]
    const = (w * b[None, :, None, None]).sum((1, 2, 3))
    sd[prefix + "0.weight"] = w * a[None, :, None, None]
    sd[prefix + "1.running_mean"] = sd[prefix + "1.running_mean"] - const


def load_state(path):
    """(model state, metadata) of an exported safetensors file (f16 there, widened to f32 here;
    its metadata) or of a `train.py` checkpoint (.pt; metadata: its arch)."""
    if path.endswith(".safetensors"):
        from safetensors import safe_open
        from safetensors.torch import load_file
        with safe_open(path, "pt") as f:
            meta = f.metadata()
        return {k: v.float() for k, v in load_file(path).items()}, meta
    ck = torch.load(path, weights_only=False)
    return ck["model"], dict(arch=ck["args"]["arch"])


def lite0_backbone_sd():
    sd, _, _ = convert(load_raw())
    fold_tf_norm(sd)
    return sd


def lite0_to_b0(sd_lite, se_bias=3.0):
    """Map lite0 backbone tensors onto b0 names: SE modules inserted as identity (fc1 anything,
    fc2.weight 0, fc2.bias = se_bias so the gate is a constant sigmoid(se_bias), compensated
    exactly by scaling the following project conv by 1/sigmoid(se_bias)); BN eps 1e-3 -> 1e-5
    compensated in running_var. Activations (SiLU vs ReLU6) and padding differ: fine-tune."""
    b0 = build("efficientnet_b0")
    tgt = b0.state_dict()
    out = {}
    s = torch.sigmoid(torch.tensor(se_bias))
    for k, v in sd_lite.items():
        parts = k.split(".")
        if len(parts) > 4 and parts[4] == "block":  # backbone.features.i.j.block.k....
            kk, e1 = int(parts[5]), parts[2] == "1"
            se_at = 1 if e1 else 2
            if kk >= se_at:
                parts[5] = str(kk + 1)
            if kk == se_at and parts[6] == "0":  # project conv after SE: compensate SE scale
                v = v / s
        nk = ".".join(parts)
        if nk.endswith("running_var"):
            v = v + (1e-3 - 1e-5)
        out[nk] = v
    for k, v in tgt.items():
        if ".fc1." in k and k.startswith("backbone.features"):
            out[k] = v  # default init
        elif ".fc2.weight" in k and k.startswith("backbone.features"):
            out[k] = torch.zeros_like(v)
        elif ".fc2.bias" in k and k.startswith("backbone.features"):
            out[k] = torch.full_like(v, se_bias)
        elif k.endswith("num_batches_tracked") and k.startswith("backbone.features") and k not in out:
            out[k] = v  # exported files carry none
    missing = [k for k in tgt if k.startswith("backbone.features") and k not in out]
    assert not missing, missing[:5]
    return out


def preprocess(img01):
    """[3,H,W] float RGB in [0,1] -> [3,300,300], exactly like SSD's GeneralizedRCNNTransform."""
    x = (img01 - MEAN) / STD
    return F.interpolate(x[None], size=(300, 300), mode="bilinear", align_corners=False)[0]


@torch.no_grad()
def gated_infer(model, imgs01):
    """Full (ungated) detections and gate probability for a list of [3,H,W] images in [0,1].
    Returns [(boxes [N,4] in original pixels, scores [N], p_person, early p_person or None)]."""
    from torchvision.models.detection.image_list import ImageList
    sizes = [tuple(im.shape[-2:]) for im in imgs01]
    x = torch.stack([preprocess(im) for im in imgs01])
    taps = model.backbone.taps(x)
    p = torch.softmax(model.gate(taps[-1]), 1)[:, 1]
    early = getattr(model, "gate_early", None)
    pe = torch.softmax(early(taps[1]), 1)[:, 1].tolist() if early is not None else [None] * len(imgs01)
    feats = model.backbone.extras(taps)
    head = model.head(feats)
    il = ImageList(x, [(300, 300)] * len(imgs01))
    anchors = model.anchor_generator(il, feats)
    dets = model.postprocess_detections(head, anchors, il.image_sizes)
    dets = model.transform.postprocess(dets, il.image_sizes, sizes)
    out = []
    for d, pi, pei in zip(dets, p.tolist(), pe):
        keep = d["labels"] == 1
        out.append((d["boxes"][keep], d["scores"][keep], pi, pei))
    return out
