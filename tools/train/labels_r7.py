"""Round-7 targets from the ensemble's labels (`python -m teachers label`).

Per training image: COCO photos (`label == "gt"`) and the person-free photos checked by eye
(`"empty"`) keep the manifest's boxes; every other item (`"teacher"`) takes the ensemble's fused
boxes >= `pos` as positives and those in [`lo`, `pos`) as ignore regions (never mined as
negatives). Each box carries its fused score (1 for a manifest box) through augmentation, so a
view's ignore regions and its gate target come from the boxes that survive in that view.

Gate target of a view: for manifest-labelled items 1 if a box survives, else 0; for
ensemble-labelled ones min(1, max surviving score / `gate_full`): the ensemble's confidence that
a person is in the frame, full at `gate_full` (0.45, where the ensemble's precision on the
TRAINING COCO photos is 0.98).
"""
import json

import torch

POS, LO, GATE_FULL = 0.25, 0.05, 0.45


def load_labels(path):
    with open(path) as f:
        return json.load(f)["labels"]


def item_boxes(it, labels, pos=POS, lo=LO):
    """(boxes [N,4], scores [N], from_manifest) of one manifest item: the manifest's boxes
    (score 1) for "gt"/"empty" items, the ensemble's boxes >= lo otherwise."""
    if it["label"] in ("gt", "empty"):
        b = torch.tensor(it["boxes"], dtype=torch.float32).reshape(-1, 4)
        return b, torch.ones(len(b)), True
    if it["path"] not in labels:
        raise SystemExit(f"{it['path']}: no ensemble labels (run `python -m teachers label`)")
    d = torch.tensor(labels[it["path"]], dtype=torch.float32).reshape(-1, 5)
    d = d[d[:, 4] >= lo]
    return d[:, :4].clone(), d[:, 4].clone(), False


def split_view(boxes, idx, scores, from_manifest, pos=POS, gate_full=GATE_FULL):
    """A view's (positives [P,4], ignore regions [I,4], gate target) from its surviving boxes
    and their indices `idx` into the item's `scores`."""
    s = scores[idx] if len(idx) else torch.zeros(0)
    keep = s >= pos
    if from_manifest:
        gate = float(len(boxes) > 0)
    else:
        gate = min(1.0, float(s.max()) / gate_full) if len(s) else 0.0
    return boxes[keep].reshape(-1, 4), boxes[~keep].reshape(-1, 4), gate


def is_background(it, scores, from_manifest, below=0.15):
    """A person-free image the composites may paste onto: no manifest box, and no ensemble box
    scoring `below` or more (its uncertain people would become unlabelled background)."""
    if from_manifest:
        return len(scores) == 0
    return len(scores) == 0 or float(scores.max()) < below
