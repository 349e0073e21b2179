"""The ensemble teacher: every member on the image and on its mirror image, fused by weighted
box fusion with one weight per member (both views of a member share it). The weights come from
the members' AP50 on the labelled COCO photos of the TRAINING split (`choose_weights`)."""
import numpy as np

from .base import Teacher, load_rgb
from .cache import FLIP
from .metrics import ap50, pr_table
from .wbf import flip_back, fuse

IOU_THR = 0.55
POWERS = (0.0, 1.0, 2.0, 4.0)  # weight = AP50 ** power; 0 = equal weights


class Ensemble(Teacher):
    name = "ensemble"

    def __init__(self, members, weights, tta=True, iou_thr=IOU_THR):
        self.members, self.weights, self.tta, self.iou_thr = members, list(weights), tta, iou_thr

    def detect(self, image):
        rgb = load_rgb(image)
        views, ws = [], []
        for t, w in zip(self.members, self.weights):
            views.append(t.detect(rgb))
            ws.append(w)
            if self.tta:
                views.append(flip_back(t.detect(np.ascontiguousarray(rgb[:, ::-1])), rgb.shape[1]))
                ws.append(w)
        return fuse(views, ws, self.iou_thr)


def fuse_cached(caches, weights, path, tta=True, iou_thr=IOU_THR):
    """The ensemble's boxes for one image from the members' cached detections.
    caches: {name: cache}; weights: {name: weight}."""
    views, ws = [], []
    for name, w in weights.items():
        for key in (path, path + FLIP) if tta else (path,):
            views.append(caches[name][key])
            ws.append(w)
    return fuse(views, ws, iou_thr)


def choose_weights(caches, items):
    """Weights from the members' AP50 (their own, unflipped) on `items` (the TRAINING split's
    COCO photos): AP50 ** p, with p in POWERS chosen by the fused ensemble's AP50 on the same
    items. Returns (weights, record of every candidate's AP50)."""
    gts = [it["boxes"] for it in items]
    aps = {n: ap50([c[it["path"]] for it in items], gts) for n, c in caches.items()}
    rec = {"members_ap50": aps, "candidates": {}}
    best = None
    for p in POWERS:
        top = max(aps.values())
        w = {n: (a / top) ** p for n, a in aps.items()}
        ap = ap50([fuse_cached(caches, w, it["path"]) for it in items], gts)
        rec["candidates"][f"AP50^{p:g}"] = dict(weights=w, ap50=ap)
        if best is None or ap > best[1]:
            best = (w, ap, p)
    # the ensemble's scores are agreement-weighted, lower than any one teacher's: where its
    # precision and recall fall on these photos is what a training run sets its label bands by
    pr = pr_table([fuse_cached(caches, best[0], it["path"]) for it in items], gts)
    rec.update(power=best[2], weights=best[0], ensemble_ap50=best[1], ensemble_pr=pr)
    return best[0], rec
