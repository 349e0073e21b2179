"""Train the gated SSD (L = L_multibox + beta * L_binary) on 2 CPU cores.

Budget tricks: augmented views are made once (`views`) and stored as 300x300 uint8; the frozen
early backbone (features.0..FREEZE) is run once per view (`cache`) and its taps at features.3 and
features.5 stored in f16; `train` then runs only features.6..8, extras, SSD head and gate.
For b0, `mimic` first fits b0's features.0..5 (initialised from lite0 convs, SE = identity) to
the lite0 taps on the same views, then `cache`/`train` as for lite0 (init from the trained lite0).

  python train.py views  --out /work/scratch/train/views.pt
  python train.py cache  --arch efficientnet_lite0 --views ... --out cache_lite0.pt
  python train.py train  --arch efficientnet_lite0 --cache cache_lite0.pt --run lite0 --epochs 24
"""
import argparse
import json
import math
import os
import random
import time

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from torchvision.models.detection import _utils as det_utils
from torchvision.models.detection.image_list import ImageList
from torchvision.ops import boxes as box_ops
from tqdm import tqdm

from augment import make_aug
from common import MEAN, SCRATCH, STD, build, lite0_backbone_sd, lite0_to_b0, load_state, widths
from gated_ssd.model import Gate
from prep_data import EXTRA_SOURCES, RELABEL_SCORE, relabelled

torch.set_num_threads(2)
PAUSE = os.environ.get("TRAIN_PAUSE_FILE", "/work/scratch/PAUSE")


def pause():
    """Sleep while the coordination file exists (someone is taking benchmark measurements)."""
    waited = False
    while os.path.exists(PAUSE):
        if not waited:
            print("paused (", PAUSE, ")", flush=True)
            waited = True
        time.sleep(5)


def n_views(it):
    person = bool(it["boxes"])
    return {"coco128": 16 if person else 6, "vtest": 2, "photos": 12 if person else 8,
            "extra": 12 if person else 8, "extra6": 12 if person else 8}[it["source"]]


def n_views_r2(it):
    """Round 2: many more real views (same SSD augmentation), plus copy-paste composites."""
    person = bool(it["boxes"])
    return {"coco128": 40 if person else 16, "vtest": 4, "photos": 20 if person else 16,
            "extra": 24 if person else 16, "extra6": 24 if person else 16}[it["source"]]


def cmd_views(a):
    if a.recipe == "r2":
        return cmd_views_r2(a)
    if a.recipe == "r7":
        return cmd_views_r7(a)
    items = [it for it in json.load(open(a.manifest)) if it["split"] == "train"]
    random.seed(a.seed)
    torch.manual_seed(a.seed)
    aug = make_aug()
    imgs, boxes, meta = [], [], []
    for it in tqdm(items, desc="views"):
        u8 = load_u8(it["path"])
        b0 = torch.tensor(it["boxes"], dtype=torch.float32).reshape(-1, 4)
        for v in range(n_views(it)):
            im, bb = view_300(*((u8, b0) if v == 0 else aug(u8, b0)))
            imgs.append(im)
            boxes.append(bb)
            meta.append(dict(path=it["path"], source=it["source"], view=v))
    torch.save(dict(imgs=torch.stack(imgs), boxes=boxes, meta=meta), a.out)
    print("views", len(imgs), "with person", sum(len(b) > 0 for b in boxes))


def load_u8(path):
    return torch.from_numpy(np.asarray(Image.open(path).convert("RGB")).copy()).permute(2, 0, 1)


def view_300(im, bb):
    """A view as training stores it: [3,300,300] uint8 (bilinear resize unless already that
    size) and its boxes [N,4] float scaled with it."""
    h, w = im.shape[-2:]
    if (h, w) != (300, 300):
        im = F.interpolate(im[None].float(), size=(300, 300), mode="bilinear", align_corners=False)[0]
        bb = bb * torch.tensor([300 / w, 300 / h, 300 / w, 300 / h])
    return im.round().clamp(0, 255).to(torch.uint8), bb.reshape(-1, 4).float()


def capped(it, u8, b0):
    """Wallpapers of the extra sources (up to 4K) cut to 1024 px on the long side: views are 300 px."""
    if it["source"] not in EXTRA_SOURCES or max(u8.shape[-2:]) <= 1024:
        return u8, b0
    f = 1024 / max(u8.shape[-2:])
    u8 = F.interpolate(u8[None].float(), scale_factor=f, mode="bilinear", antialias=True)[0]
    return u8.round().clamp(0, 255).to(torch.uint8), b0 * f


def composites(a, person_items, bg_items, groups):
    """`--composites` copy-paste views (image, boxes, meta) from these person images and backgrounds."""
    from copypaste import PERSON_GROUP_P, CopyPaste
    cp = CopyPaste(person_items, bg_items, groups, PERSON_GROUP_P, seed=a.seed)
    print("person crops", {g: len(v) for g, v in cp.crops.items()}, "person images", len(person_items),
          "backgrounds", len(bg_items))
    for k in tqdm(range(a.composites), desc="composites", mininterval=10):
        pause()
        kind, im, bb = cp.mixed(random.random())
        yield im, bb, dict(path=f"composite/{kind}/{k}", source="composite", view=k)


def cmd_views_r2(a):
    """Real SSD-augmented views (n_views_r2 per training image) + `--composites` copy-paste views
    (70 % crops of persons, 15 % whole person images shrunk onto a background, 15 % person-free
    composites with distractor patches). Only the TRAIN split is read. With `--sources`, only
    those sources' images give real views and composite backgrounds (person crops still come
    from every training image): the views a new source adds to an existing views file."""
    from copypaste import person_group
    items = [it for it in json.load(open(a.manifest)) if it["split"] == "train"]
    known = {it["source"] for it in items}
    sources = set(a.sources.split(",")) if a.sources else known
    if sources - known:
        raise SystemExit(f"--sources {a.sources}: no TRAIN items from {sorted(sources - known)}")
    random.seed(a.seed)
    torch.manual_seed(a.seed)
    aug = make_aug()
    imgs, boxes, meta = [], [], []
    person_items, bg_items, groups = [], [], []

    def add(im, bb, m_):
        im, bb = view_300(im, bb)
        imgs.append(im)
        boxes.append(bb)
        meta.append(m_)

    for it in tqdm(items, desc="real views", mininterval=10):
        u8 = load_u8(it["path"])
        b0 = torch.tensor(it["boxes"], dtype=torch.float32).reshape(-1, 4)
        u8, b0 = capped(it, u8, b0)
        if len(b0):
            person_items.append((u8, b0))
            groups.append(person_group(it["source"]))
        elif it["source"] in sources:
            bg_items.append((u8, b0))
        if it["source"] not in sources:
            continue
        for v in range(n_views_r2(it)):
            pause()
            im, bb = (u8, b0) if v == 0 else aug(u8, b0)
            add(im, bb, dict(path=it["path"], source=it["source"], view=v))
    for im, bb, m_ in composites(a, person_items, bg_items, groups):
        add(im, bb, m_)
    torch.save(dict(imgs=torch.stack(imgs), boxes=boxes, meta=meta), a.out)
    print("views", len(imgs), "with person", sum(len(b) > 0 for b in boxes),
          "boxes", sum(len(b) for b in boxes))


def cmd_views_r7(a):
    """Round 7: round 2's views and composites (n_views_r2 per image, `--composites N`) on the
    ensemble's labels (`--labels`, `labels_r7.py`): positives >= `--pos`, ignore regions from the
    band [`--ignore_lo`, `--pos`) carried through each view's augmentation with the boxes, and a
    soft gate target per view. Stores `ign` and `gate_t` beside `boxes`."""
    from copypaste import person_group
    from labels_r7 import is_background, item_boxes, load_labels, split_view
    items = [it for it in json.load(open(a.manifest)) if it["split"] == "train"]
    labels = load_labels(a.labels)
    random.seed(a.seed)
    torch.manual_seed(a.seed)
    aug = make_aug()
    out = dict(imgs=[], boxes=[], ign=[], gate_t=[], meta=[])
    person_items, bg_items, groups = [], [], []

    def add(im, pos, ign, gate, m_):
        n = len(pos)
        im, bb = view_300(im, torch.cat([pos.reshape(-1, 4), ign.reshape(-1, 4)]))
        for k, v in zip(("imgs", "boxes", "ign", "gate_t", "meta"), (im, bb[:n], bb[n:], gate, m_)):
            out[k].append(v)

    for it in tqdm(items, desc="real views", mininterval=10):
        u8 = load_u8(it["path"])
        b0, sc, gt = item_boxes(it, labels, a.pos, a.ignore_lo)
        u8, b0 = capped(it, u8, b0)
        if (sc >= a.pos).any():
            person_items.append((u8, b0[sc >= a.pos]))
            groups.append(person_group(it["source"]))
        elif is_background(it, sc, gt):
            bg_items.append((u8, b0[:0]))
        idx0 = torch.arange(len(b0))
        for v in range(n_views_r2(it)):
            pause()
            im, bb, idx = (u8, b0, idx0) if v == 0 else aug(u8, b0, idx0)
            pos, ign, gate = split_view(bb, idx, sc, gt, a.pos)
            add(im, pos, ign, gate, dict(path=it["path"], source=it["source"], view=v))
    for im, bb, m_ in composites(a, person_items, bg_items, groups):
        add(im, bb, torch.zeros(0, 4), float(len(bb) > 0), m_)
    out["imgs"] = torch.stack(out["imgs"])
    torch.save(out, a.out)
    print("views", len(out["imgs"]), "with person", sum(len(b) > 0 for b in out["boxes"]),
          "boxes", sum(len(b) for b in out["boxes"]), "ignore regions", sum(len(b) for b in out["ign"]),
          "mean gate target", round(sum(out["gate_t"]) / len(out["gate_t"]), 3))


def init_model(a):
    """Model with the right backbone init (features.0..5 weights are what the cache used)."""
    # --init: a train/gate checkpoint (.pt) or an exported file such as weights/person.safetensors
    src = load_state(a.init)[0] if a.init else None
    # an init with a narrower gate (the shipped file's is 64 wide) keeps its width
    gw = widths(src) if src and "gate.conv.weight" in src else {}
    m = build(a.arch, **gw)
    if a.arch == "efficientnet_lite0":
        m.load_state_dict(lite0_backbone_sd(), strict=False)
    else:
        m.load_state_dict(torch.load(a.mimic, weights_only=True), strict=False)
    # a Lite0 file or checkpoint as --init for b0 (its features have no SE): mapped onto b0 names
    lite_init = a.init and a.arch == "efficientnet_b0" and any(k.startswith("backbone.features") for k in src) \
        and not any(".fc1." in k for k in src if k.startswith("backbone.features"))
    if lite_init and a.recal_upto > a.freeze:
        # the --mimic backbone was recalibrated from this init's features (cache --recal_from):
        # its BN statistics are b0's, so only the extras, head and gate come from --init
        src = {k: v for k, v in src.items() if not k.startswith("backbone.features")}
        lite_init = False
    if a.init:  # e.g. the trained lite0 for b0: features.6.. + extras/head/gate
        if lite_init:
            feats = {k: v for k, v in src.items() if k.startswith("backbone.features")}
            mapped = lite0_to_b0(feats)
            src = {**{k: v for k, v in src.items() if not k.startswith("backbone.features")}, **mapped}
        keep = {k: v for k, v in src.items() if not any(
            k.startswith(f"backbone.features.{i}.") for i in range(a.freeze + 1))}
        r = m.load_state_dict(keep, strict=False)
        print("init from", a.init, "missing", len(r.missing_keys), "unexpected", len(r.unexpected_keys))
    return m


@torch.no_grad()
def recal_bn(a, v):
    """b0 from lite0 convs without `mimic`: re-estimate the BN statistics of features.0..N under
    SiLU/SE (N = --recal_upto, default --freeze; cumulative average over `--recal_bn` views);
    writes the backbone to --mimic. The convs are ImageNet lite0's, or with --recal_from those
    of a trained lite0 file (its features.freeze+1.. are trained; features.0..freeze are
    ImageNet's anyway)."""
    m = build("efficientnet_b0")
    lite = lite0_backbone_sd()
    if a.recal_from:
        lite = {**lite, **{k: v for k, v in load_state(a.recal_from)[0].items()
                           if k.startswith("backbone.features")}}
    m.load_state_dict(lite0_to_b0(lite), strict=False)
    f = m.backbone.features[:max(a.freeze, a.recal_upto) + 1].eval()
    for mod in f.modules():
        if isinstance(mod, torch.nn.BatchNorm2d):
            mod.reset_running_stats()
            mod.momentum = None
            mod.train()  # only BN: stochastic depth and the rest stay in eval mode
    idx = torch.randperm(len(v["imgs"]), generator=torch.Generator().manual_seed(a.seed))[:a.recal_bn]
    for i in tqdm(range(0, len(idx), 32), desc="recal bn"):
        f((v["imgs"][idx[i:i + 32]].float() / 255 - MEAN) / STD)
    torch.save({k: t for k, t in m.state_dict().items() if k.startswith("backbone.features")}, a.mimic)


@torch.no_grad()
def cmd_cache(a):
    v = torch.load(a.views, weights_only=False)
    if a.arch == "efficientnet_b0" and a.recal_bn:
        recal_bn(a, v)
    m = init_model(a).eval()
    t3, t5, t8 = [], [], []
    for i in tqdm(range(0, len(v["imgs"]), 32), desc="cache", mininterval=10):
        pause()
        x = (v["imgs"][i:i + 32].float() / 255 - MEAN) / STD
        for j, f in enumerate(m.backbone.features[:a.freeze + 1]):
            x = f(x)
            if j == 3:
                t3.append(x.half())
            if j == 5:
                t5.append(x.half())
        if a.freeze == 8:
            t8.append(x.half())
    out = dict(t3=torch.cat(t3), boxes=v["boxes"], meta=v["meta"], freeze=a.freeze, arch=a.arch)
    out.update({k: v[k] for k in ("ign", "gate_t") if k in v})  # round 7's views: ignore regions, gate targets
    if t5:  # --freeze 3 stops at features.3: training recomputes features.4..5
        out["t5"] = torch.cat(t5)
    if t8:
        out["t8"] = torch.cat(t8)
    torch.save(out, a.out)


def cmd_ignore(a):
    """Teacher run on every stored view (`--views`, one file; `--out` written beside the cache made
    from it). Pseudo-labels keep the teacher's boxes >= 0.5 only, and on the walkway the teacher
    scores many real pedestrians lower: training would mine them as hard negatives. So, per view
    with person labels from the teacher (every source but coco128, whose labels are COCO's), its
    detections >= `--ignore_lo` that match no label (IoU < 0.5) become ignore regions: anchors
    on them are left out of the negatives (`multibox_loss`). Views of the walkway frames in
    prep_data.VTEST_RELABEL (no box >= 0.5, people by eye) take the detections >= RELABEL_SCORE
    (0.3) as labels, as prep_data labels the frames themselves."""
    from teacher import Teacher
    v = torch.load(a.views, weights_only=False)
    t = Teacher()
    ignore, relabel = [], {}
    for i in tqdm(range(len(v["boxes"])), desc="teacher on views", mininterval=10):
        pause()
        mt, bb = v["meta"][i], v["boxes"][i]
        d = torch.from_numpy(t(np.ascontiguousarray(v["imgs"][i].permute(1, 2, 0).numpy())))
        if relabelled(mt["source"], mt["path"]) and not len(bb):
            relabel[i] = bb = d[d[:, 4] >= RELABEL_SCORE, :4].reshape(-1, 4)
        d = d[d[:, 4] >= a.ignore_lo, :4]
        if mt["source"] == "coco128" or not len(bb) or not len(d):
            ignore.append(torch.zeros(0, 4))
            continue
        ignore.append(d[box_ops.box_iou(d, bb).max(1).values < 0.5])
    torch.save(dict(ignore=ignore, relabel=relabel, paths=[m_["path"] for m_ in v["meta"]], lo=a.ignore_lo,
                    views=a.views), a.out)
    print("views", len(ignore), "with ignore regions", sum(len(x) > 0 for x in ignore), "regions",
          sum(len(x) for x in ignore), "relabelled", len(relabel))


def load_ignore(spec, c):
    """`--ignore` files (comma list, in the order of `--cache`'s parts): per-view ignore regions,
    and the relabelled views' boxes written into `c`. Checked against the cache's views."""
    ign, paths, rel = [], [], 0
    for p in spec.split(","):
        f = torch.load(p, weights_only=False)
        for i, bb in f["relabel"].items():
            c["boxes"][len(ign) + i] = bb
        rel += len(f["relabel"])
        ign += f["ignore"]
        paths += f["paths"]
    if paths != [m_["path"] for m_ in c["meta"]]:
        raise SystemExit(f"--ignore {spec}: its views are not the cache's ({len(paths)} vs {len(c['meta'])})")
    print("ignore regions on", sum(len(x) > 0 for x in ign), "views; relabelled views", rel, flush=True)
    return ign


def load_cache(spec):
    """One cache file, or several joined by commas (a new source's cache beside an existing one,
    made with the same --arch and --freeze): tensors concatenated, lists extended. Caches made
    before `arch` was stored (rounds 1-4) count as the arch of the others."""
    parts = [torch.load(p, weights_only=False) for p in spec.split(",")]
    arch = {p["arch"] for p in parts if "arch" in p}
    if len(arch) > 1:
        raise SystemExit(f"caches {spec} come from different backbones: {sorted(arch)}")
    for p in parts:
        p.setdefault("arch", next(iter(arch), None))
    keys = set(parts[0])
    if any(set(p) != keys for p in parts):
        raise SystemExit(f"caches {spec} hold different taps: {[sorted(p) for p in parts]}")
    out = {}
    for k in keys:
        v = [p[k] for p in parts]
        if torch.is_tensor(v[0]):
            out[k] = torch.cat(v)
        elif isinstance(v[0], list):
            out[k] = sum(v, [])
        elif any(x != v[0] for x in v):
            raise SystemExit(f"caches {spec} differ in {k}: {v}")
        else:
            out[k] = v[0]
    return out


def multibox_loss(m, targets, head, anchors, min_neg, ignores=None):
    """torchvision SSD.compute_loss, plus at least `min_neg` hard negatives per image so that
    person-free images also teach the classifier (torchvision mines 3 x positives only).
    `ignores`: per image, boxes whose anchors (IoU >= 0.5, not matched to a label) are never
    negatives."""
    matched = []
    for t, anc in zip(targets, anchors):
        if t["boxes"].numel() == 0:
            matched.append(torch.full((anc.size(0),), -1, dtype=torch.int64, device=anc.device))
            continue
        matched.append(m.proposal_matcher(box_ops.box_iou(t["boxes"], anc)))
    bbox_reg, cls_logits = head["bbox_regression"], head["cls_logits"]
    num_fg, bbox_loss, cls_targets = 0, [], []
    for t, br, anc, mi in zip(targets, bbox_reg, anchors, matched):
        fg = torch.where(mi >= 0)[0]
        fmi = mi[fg]
        num_fg += fg.numel()
        mgt = t["boxes"][fmi]
        br, anc = br[fg, :], anc[fg, :]
        tr = m.box_coder.encode_single(mgt, anc)
        bbox_loss.append(F.smooth_l1_loss(br, tr, reduction="sum"))
        gt = torch.zeros((cls_logits.size(1),), dtype=torch.int64, device=cls_logits.device)
        gt[fg] = t["labels"][fmi]
        cls_targets.append(gt)
    bbox_loss = torch.stack(bbox_loss)
    cls_targets = torch.stack(cls_targets)
    num_classes = cls_logits.size(-1)
    cls_loss = F.cross_entropy(cls_logits.view(-1, num_classes), cls_targets.view(-1),
                               reduction="none").view(cls_targets.size())
    fg_idx = cls_targets > 0
    num_neg = (m.neg_to_pos_ratio * fg_idx.sum(1, keepdim=True)).clamp(min=min_neg)
    neg = cls_loss.clone()
    neg[fg_idx] = -float("inf")
    ign = torch.zeros_like(fg_idx)
    for j, (ib, anc) in enumerate(zip(ignores or [], anchors)):
        if len(ib):
            ign[j] = (box_ops.box_iou(ib, anc).max(0).values >= 0.5) & ~fg_idx[j]
    neg[ign] = -float("inf")
    _, idx = neg.sort(1, descending=True)
    _, order = idx.sort(1)
    bg_idx = (order < num_neg) & ~ign
    N = max(1, num_fg)
    return bbox_loss.sum() / N, (cls_loss[fg_idx].sum() + cls_loss[bg_idx].sum()) / N


def forward_from_cache(m, t3, t5, freeze, t8=None):
    """Heads (and the unfrozen features) from the cached taps: features.freeze+1..8 run from the
    cached features.3 (freeze 3) or features.5 (freeze 5) output; freeze 8 uses the cached t8."""
    if t8 is not None:
        x = t8
    else:
        assert freeze in (3, 5), "the cache holds the features.3 and features.5 taps"
        x = t3 if freeze == 3 else t5
        for i in range(freeze + 1, 9):
            x = m.backbone.features[i](x)
            if i == 5:
                t5 = x  # trained features.4..5: the heads read the recomputed tap
    taps = [t3, t5, x]
    gate = m.gate(x)
    feats = m.backbone.extras(taps)
    return gate, m.head(feats), feats


def cmd_train(a):
    run_dir = os.path.join(SCRATCH, "runs", a.run)
    os.makedirs(run_dir, exist_ok=True)
    c = load_cache(a.cache)
    if c["arch"] not in (None, a.arch):
        raise SystemExit(f"--cache {a.cache} holds {c['arch']} features, --arch is {a.arch}")
    ign = load_ignore(a.ignore, c) if a.ignore else c.get("ign")  # round 7: the views' own ignore regions
    gate_t = torch.tensor(c["gate_t"]) if "gate_t" in c else None
    n = len(c["boxes"])
    m = init_model(a)
    for i in range(a.freeze + 1):
        for p in m.backbone.features[i].parameters():
            p.requires_grad_(False)
    bb = [p for i in range(a.freeze + 1, 9) for p in m.backbone.features[i].parameters()]
    new = [p for n_, p in m.named_parameters() if not n_.startswith("backbone.features")]
    groups = ([dict(params=bb, lr=a.lr * a.bb_lr_mult)] if bb else []) + [dict(params=new, lr=a.lr)]
    opt = torch.optim.SGD(groups, momentum=0.9, weight_decay=5e-4)
    use_t8 = a.freeze == 8
    if use_t8:
        assert "t8" in c, "--freeze 8 needs a cache made with --freeze 8"
    base = [g["lr"] for g in opt.param_groups]
    steps_per_epoch = math.ceil(n / a.bs)
    total = a.epochs * steps_per_epoch
    start_epoch, log = 0, []
    ck = os.path.join(run_dir, "last.pt")
    if os.path.exists(ck) and not a.fresh:
        s = torch.load(ck, weights_only=False)
        m.load_state_dict(s["model"])
        opt.load_state_dict(s["opt"])
        start_epoch, log = s["epoch"], s["log"]
        print("resumed at epoch", start_epoch)
    # sample weights: balance empty vs person views a bit, favour real-GT photos over vtest
    w = torch.tensor([(1.0 if len(b) else a.empty_w) * (a.vtest_w if mt["source"] == "vtest" else 1.0)
                      for b, mt in zip(c["boxes"], c["meta"])])
    if a.steps:  # size the run in steps (epochs = passes of n samples)
        a.epochs = math.ceil(a.steps / steps_per_epoch)
        total = a.steps
    ilist_anchor = None
    t0 = time.time()
    for ep in range(start_epoch, a.epochs):
        m.train()
        # The whole backbone stays in eval mode, trained layers included: BatchNorm keeps its
        # ImageNet statistics (frozen BN, as torchvision's detection backbones) and stochastic
        # depth is off, so unfreezing features.6..8 does not shift what the heads were trained on.
        m.backbone.features.eval()
        g = torch.Generator().manual_seed(a.seed + ep)
        order = torch.multinomial(w, n, replacement=True, generator=g)
        pbar = tqdm(range(steps_per_epoch), desc=f"{a.run} ep{ep + 1}/{a.epochs}", mininterval=30)
        sums = np.zeros(4)
        k = 0
        for s_ in pbar:
            it = ep * steps_per_epoch + s_
            if it >= total:
                break
            pause()
            lr_f = min(1.0, (it + 1) / a.warmup) * 0.5 * (1 + math.cos(math.pi * it / total))
            for gr, b_ in zip(opt.param_groups, base):
                gr["lr"] = b_ * lr_f
            idx = order[s_ * a.bs:(s_ + 1) * a.bs]
            t3 = c["t3"][idx].float()
            t5 = c["t5"][idx].float() if a.freeze != 3 else None  # freeze 3: recomputed
            t8 = c["t8"][idx].float() if use_t8 else None
            tg = [dict(boxes=c["boxes"][j], labels=torch.ones(len(c["boxes"][j]), dtype=torch.int64))
                  for j in idx.tolist()]
            gate, head, feats = forward_from_cache(m, t3, t5, a.freeze, t8)
            if ilist_anchor is None or len(ilist_anchor) != len(idx):
                il = ImageList(torch.zeros(1, 3, 300, 300).expand(len(idx), -1, -1, -1), [(300, 300)] * len(idx))
                ilist_anchor = m.anchor_generator(il, feats)
            l_reg, l_cls = multibox_loss(m, tg, head, ilist_anchor, a.min_neg,
                                         [ign[j] for j in idx.tolist()] if ign else None)
            if gate_t is None:
                l_gate = F.cross_entropy(gate, torch.tensor([int(len(t["boxes"]) > 0) for t in tg]))
            else:  # soft target: the ensemble's confidence that a person is in the view
                y = gate_t[idx]
                l_gate = F.cross_entropy(gate, torch.stack([1 - y, y], 1))
            loss = l_reg + l_cls + a.beta * l_gate
            opt.zero_grad(set_to_none=True)
            loss.backward()
            gn = torch.nn.utils.clip_grad_norm_([p for gr in opt.param_groups for p in gr["params"]], a.clip)
            if not torch.isfinite(loss):
                raise SystemExit(f"non-finite loss at step {it}: diverged")
            opt.step()
            sums += [loss.item(), l_reg.item(), l_cls.item(), l_gate.item()]
            k = s_ + 1
            pbar.set_postfix(loss=f"{sums[0] / k:.3f}", reg=f"{sums[1] / k:.3f}", cls=f"{sums[2] / k:.3f}",
                             gate=f"{sums[3] / k:.3f}")
        k = max(k, 1)
        log.append(dict(epoch=ep + 1, step=min(total, (ep + 1) * steps_per_epoch), loss=sums[0] / k, reg=sums[1] / k,
                        cls=sums[2] / k, gate=sums[3] / k, lr=opt.param_groups[-1]["lr"], grad_norm=float(gn),
                        wall_s=round(time.time() - t0, 1)))
        print(json.dumps(log[-1]), flush=True)
        torch.save(dict(model=m.state_dict(), opt=opt.state_dict(), epoch=ep + 1, log=log, args=vars(a)), ck + ".tmp")
        os.replace(ck + ".tmp", ck)
    torch.save(dict(model=m.state_dict(), log=log, args=vars(a)), os.path.join(run_dir, "final.pt"))


def fit_gate(a, g, w, loss_of, name, warmup=1):
    """SGD on gate `g` alone: per epoch len(w) samples drawn by weight `w`, batches of a.bs,
    `loss_of(indices)` the batch's loss, cosine LR (after `warmup` steps). Returns the log."""
    g.train()
    opt = torch.optim.SGD(g.parameters(), lr=a.lr, momentum=0.9, weight_decay=5e-4)
    n, t0, log = len(w), time.time(), []
    steps, st = a.epochs * math.ceil(n / a.bs), 0
    for ep in range(a.epochs):
        order = torch.multinomial(w, n, replacement=True, generator=torch.Generator().manual_seed(a.seed + ep))
        tot = 0.0
        for i in range(0, n, a.bs):
            for gr in opt.param_groups:
                gr["lr"] = a.lr * min(1.0, (st + 1) / warmup) * 0.5 * (1 + math.cos(math.pi * st / steps))
            idx = order[i:i + a.bs]
            loss = loss_of(idx)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            st += 1
            tot += loss.item() * len(idx)
        log.append({"epoch": ep + 1, name: tot / n, "wall_s": round(time.time() - t0, 1)})
        print(json.dumps(log[-1]), flush=True)
    return log


def cmd_gate(a):
    """Second stage for the binary term: features.8 outputs of the trained detector are cached
    for every view and the gate (conv 1x1 + fc) alone is trained on them with beta * L_binary
    (the multibox part is unaffected since nothing it uses changes)."""
    c = load_cache(a.cache)
    ck = torch.load(a.init, weights_only=False)  # the trained detector (same arch)
    m = build(ck["args"]["arch"], gate_width=ck["model"]["gate.conv.weight"].shape[0])
    m.load_state_dict(ck["model"])
    m.eval()
    if a.gate_width and a.gate_width != m.gate.conv.out_channels:
        m.gate = Gate(1280, a.gate_width)  # a narrower gate costs less on frames it skips
    if "t8" in c and ck["args"]["freeze"] == 8:  # backbone frozen through features.8: cached output
        f8 = c["t8"]
    else:
        f8 = []
        fz = ck["args"]["freeze"]  # features.fz+1..8 were trained: recompute them from the cached tap
        with torch.no_grad():
            for i in tqdm(range(0, len(c["boxes"]), 64), desc="features.8"):
                x = c["t3" if fz == 3 else "t5"][i:i + 64].float()
                for f in m.backbone.features[fz + 1:]:
                    x = f(x)
                f8.append(x.half())
        f8 = torch.cat(f8)
    y = torch.tensor([int(len(b) > 0) for b in c["boxes"]])
    src = torch.tensor([mt["source"] == "vtest" for mt in c["meta"]])
    w = torch.where(y == 1, 1.0, a.empty_w) * torch.where(src, a.vtest_w, 1.0)
    if a.negatives:
        crops = person_free_crops(a, a.negatives)
        with torch.no_grad():
            fn = [m.backbone.features((crops[i:i + 32].float() / 255 - MEAN) / STD).half()
                  for i in tqdm(range(0, len(crops), 32), desc="negatives features.8", mininterval=10)]
        f8 = torch.cat([f8] + fn)
        y = torch.cat([y, torch.zeros(len(crops), dtype=y.dtype)])
        w = torch.cat([w, torch.full((len(crops),), a.empty_w)])
        print(f"gate: {len(crops)} person-free crops added as negatives", flush=True)
    log = fit_gate(a, m.gate, w, lambda idx: a.beta * F.cross_entropy(m.gate(f8[idx].float()), y[idx]), "gate")
    out = dict(model=m.state_dict(), log=ck.get("log", []) + [dict(stage="gate", **r) for r in log],
               args={**ck["args"], "gate_stage": vars(a)})
    torch.save(out, a.out)


def cmd_gate_early(a):
    """The early gate: the same form as the gate (1x1 conv + SiLU, mean, dense to 2) on the
    features.5 tap of a trained detector (--init, which stays fixed), trained with the gate's
    loss (CE against the views' soft targets) on features.5 recomputed from the cached
    features.3 taps. A frame it rejects skips features.6..8, the gate, extras and heads."""
    c = load_cache(a.cache)
    sd, meta = load_state(a.init)
    sd = {k: v for k, v in sd.items() if not k.startswith("gate_early.")}  # a fresh early gate
    arch = meta["arch"]
    torch.manual_seed(a.seed)  # the fresh gate's initial weights
    m = build(arch, **{**widths(sd), "early_width": a.gate_width or 64})
    m.load_state_dict(sd, strict=False)  # exported files carry no num_batches_tracked
    m.eval()
    f45 = m.backbone.features[4:6]
    if a.t5 and os.path.exists(a.t5):  # the same --init's features.5, from an earlier run
        t5 = torch.load(a.t5)
    else:
        with torch.no_grad():  # features.4..5 as the detector was trained (freeze 3 recomputes them)
            t5 = torch.cat([f45(c["t3"][i:i + 64].float()).half()
                            for i in tqdm(range(0, len(c["boxes"]), 64), desc="features.5", mininterval=10)])
        if a.t5:
            torch.save(t5, a.t5)
    y = torch.tensor(c["gate_t"]) if "gate_t" in c else torch.tensor([float(len(b) > 0) for b in c["boxes"]])
    src = torch.tensor([mt["source"] == "vtest" for mt in c["meta"]])
    w = torch.where(torch.tensor([len(b) > 0 for b in c["boxes"]]), 1.0, a.empty_w) * torch.where(src, a.vtest_w, 1.0)
    g = m.gate_early
    log = fit_gate(a, g, w, lambda idx: F.cross_entropy(g(t5[idx].float()), torch.stack([1 - y[idx], y[idx]], 1)),
                   "gate_early", warmup=a.warmup)
    args = json.loads(meta["train_args"]) if "train_args" in meta else (
        torch.load(a.init, weights_only=False)["args"] if a.init.endswith(".pt") else dict(arch=arch))
    out = dict(model={k: v for k, v in m.state_dict().items()}, log=log,
               args={**args, "arch": arch, "early_stage": {k: v for k, v in vars(a).items() if k != "cmd"}})
    torch.save(out, a.out)
    print("wrote", a.out, flush=True)


def person_free_crops(a, n, per_image=4, tries=40):
    """Up to `n` person-free 300x300 views cut from TRAIN-split person images: random crops
    (30-80 % of the width, aspect 0.6-1.4) that touch no labelled box and no teacher detection
    scoring >= 0.05 (8 px margin), flipped at random. The scenes people walk in, without them:
    negatives for the gate, whose training set otherwise has few person-free frames."""
    items = [it for it in json.load(open(a.manifest)) if it["split"] == "train" and it["boxes"]]
    teacher = json.load(open(a.teacher))
    rng = random.Random(a.seed)
    rng.shuffle(items)
    out = []
    for it in items:
        u8 = load_u8(it["path"])
        h, w = u8.shape[-2:]
        avoid = [b[:4] for b in it["boxes"]] + [d[:4] for d in teacher.get(it["path"], []) if d[4] >= 0.05]
        got = 0
        for _ in range(tries):
            cw = int(w * rng.uniform(0.3, 0.8))
            ch = min(h, int(cw * rng.uniform(0.6, 1.4)))
            if cw < 96 or ch < 96:
                continue
            x0, y0 = rng.randint(0, w - cw), rng.randint(0, h - ch)
            if any(b[0] - 8 < x0 + cw and x0 < b[2] + 8 and b[1] - 8 < y0 + ch and y0 < b[3] + 8 for b in avoid):
                continue
            im = F.interpolate(u8[None, :, y0:y0 + ch, x0:x0 + cw].float(), size=(300, 300), mode="bilinear",
                               align_corners=False)[0]
            if rng.random() < 0.5:
                im = im.flip(-1)
            out.append(im.round().clamp(0, 255).to(torch.uint8))
            got += 1
            if got == per_image or len(out) == n:
                break
        if len(out) == n:
            break
    return torch.stack(out)


def cmd_mimic(a):
    """b0 features.0..5 (from lite0 convs, SE identity, SiLU) regress the lite0 taps (MSE)."""
    v = torch.load(a.views, weights_only=False)
    tc = torch.load(a.cache, weights_only=False)  # lite0 cache = targets
    m = build("efficientnet_b0")
    sd = lite0_to_b0(lite0_backbone_sd())
    m.load_state_dict(sd, strict=False)
    f = m.backbone.features[:6]
    f.train()
    opt = torch.optim.Adam(f.parameters(), lr=a.lr) if a.opt == "adam" else \
        torch.optim.SGD(f.parameters(), lr=a.lr, momentum=0.9, weight_decay=5e-4)
    n = len(v["imgs"])
    steps = a.epochs * math.ceil(n / a.bs)
    st, t0 = 0, time.time()
    for ep in range(a.epochs):
        perm = torch.randperm(n, generator=torch.Generator().manual_seed(a.seed + ep))
        pbar = tqdm(range(0, n, a.bs), desc=f"mimic ep{ep + 1}/{a.epochs}")
        tot = 0
        for k, i in enumerate(pbar):
            lr = a.lr * min(1.0, (st + 1) / a.warmup) * 0.5 * (1 + math.cos(math.pi * st / steps))
            for g_ in opt.param_groups:
                g_["lr"] = lr
            idx = perm[i:i + a.bs]
            x = (v["imgs"][idx].float() / 255 - MEAN) / STD
            for j, mod in enumerate(f):
                x = mod(x)
                if j == 3:
                    y3 = tc["t3"][idx].float()
                    l3 = F.mse_loss(x, y3) / y3.pow(2).mean()
            y5 = tc["t5"][idx].float()
            loss = l3 + F.mse_loss(x, y5) / y5.pow(2).mean()  # relative squared error per tap
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(f.parameters(), 10.0)
            opt.step()
            st += 1
            tot += loss.item()
            pbar.set_postfix(mse=f"{tot / (k + 1):.4f}")
        print(json.dumps(dict(epoch=ep + 1, mse=tot / (k + 1), wall_s=round(time.time() - t0, 1))), flush=True)
        out = {k_: v_ for k_, v_ in m.state_dict().items() if k_.startswith("backbone.features")}
        torch.save(out, a.out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("cmd", choices=["views", "cache", "train", "mimic", "gate", "gate_early", "ignore"])
    ap.add_argument("--manifest", default=os.path.join(SCRATCH, "data/manifest.json"))
    ap.add_argument("--arch", default="efficientnet_lite0")
    ap.add_argument("--views", default=os.path.join(SCRATCH, "views.pt"))
    ap.add_argument("--cache")
    ap.add_argument("--mimic", help="b0 backbone state (from `mimic`)")
    ap.add_argument("--init", help="checkpoint to initialise features.6.., extras, head, gate")
    ap.add_argument("--out")
    ap.add_argument("--run", default="lite0")
    ap.add_argument("--freeze", type=int, default=5, help="last frozen features index")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--bs", type=int, default=32)
    ap.add_argument("--lr", type=float, default=0.003)
    ap.add_argument("--bb_lr_mult", type=float, default=0.5)
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--beta", type=float, default=1.0)
    ap.add_argument("--min_neg", type=int, default=8)
    ap.add_argument("--empty_w", type=float, default=1.5)
    ap.add_argument("--vtest_w", type=float, default=0.5)
    ap.add_argument("--recal_bn", type=int, default=0, help="b0 cache: recalibrate BN on N views")
    ap.add_argument("--recal_upto", type=int, default=-1,
                    help="b0 cache: recalibrate BN of features.0..N (default: --freeze); train: pass the "
                    "same N when the --mimic backbone came from --recal_from, so --init gives only the heads")
    ap.add_argument("--recal_from", help="b0 cache: trained lite0 file whose backbone convs b0 starts from")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--opt", default="sgd", choices=["sgd", "adam"], help="mimic only")
    ap.add_argument("--clip", type=float, default=10.0, help="max grad norm")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--recipe", default="r1", choices=["r1", "r2", "r7"],
                    help="views: r1 (round 1), r2 (copy-paste), r7 (r2 on the ensemble's --labels)")
    ap.add_argument("--composites", type=int, default=4000, help="views r2: number of copy-paste views")
    ap.add_argument("--sources", help="views r2: comma list; only these sources give real views and backgrounds")
    ap.add_argument("--gate_width", type=int, default=0, help="gate: train a fresh gate of this width")
    ap.add_argument("--t5", help="gate_early: file keeping the recomputed features.5 taps of --init for reuse")
    ap.add_argument("--negatives", type=int, default=0,
                    help="gate: add up to N person-free crops of training person images as negatives")
    ap.add_argument("--teacher", default=os.path.join(SCRATCH, "data/teacher_dets.json"))
    ap.add_argument("--steps", type=int, default=0, help="train: total steps (overrides --epochs)")
    ap.add_argument("--ignore", help="train: ignore-region files from `ignore`, one per --cache part, same order")
    ap.add_argument("--ignore_lo", type=float, default=0.25,
                    help="ignore: lowest teacher score of a region; views r7: lowest ensemble score (use 0.05)")
    ap.add_argument("--labels", default=os.path.join(SCRATCH, "labels_r7.json"), help="views r7: ensemble labels")
    ap.add_argument("--pos", type=float, default=0.25, help="views r7: lowest ensemble score of a positive")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    dict(views=cmd_views, cache=cmd_cache, train=cmd_train, mimic=cmd_mimic, gate=cmd_gate,
         gate_early=cmd_gate_early, ignore=cmd_ignore)[a.cmd](a)


if __name__ == "__main__":
    main()
