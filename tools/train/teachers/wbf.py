"""Weighted box fusion (Solovyev et al., 2021) of several detectors' person boxes, and the
horizontal flip used for test-time augmentation. Unlike NMS, which keeps one box of a cluster,
WBF averages the cluster's boxes weighted by score, and a box that only some detectors report
is scored down by the weight of those that are missing."""
import numpy as np


def iou(box, boxes):
    """IoU of one box [4] with boxes [N, 4] (x1, y1, x2, y2)."""
    x1 = np.maximum(box[0], boxes[:, 0])
    y1 = np.maximum(box[1], boxes[:, 1])
    x2 = np.minimum(box[2], boxes[:, 2])
    y2 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area = lambda b: (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    return inter / np.maximum(area(box) + area(boxes) - inter, 1e-9)


def fuse(dets, weights, iou_thr=0.55, skip=0.02):
    """dets: one [N, 5] array (x1, y1, x2, y2, score) per model; weights: one per model.
    Returns the fused [K, 5], best first. Boxes are taken in order of weighted score; each joins
    the fused box it overlaps most if IoU > iou_thr (else starts one), and the fused box is the
    score-weighted mean of its members. Its score is sum(w * s) / sum(weights), so a box every
    model reports at score s keeps s, one reported by a single model of weight w gets w * s / W
    (more members than models are counted as the mean score times the number of models)."""
    weights = np.asarray(weights, np.float64)
    if len(dets) != len(weights):
        raise ValueError(f"{len(dets)} detection sets for {len(weights)} weights")
    rows = [(float(r[4]) * w, r[:4].astype(np.float64)) for d, w in zip(dets, weights) for r in np.asarray(d)
            if r[4] >= skip and w > 0]
    rows.sort(key=lambda r: -r[0])
    members, fused = [], np.zeros((0, 4))
    for ws, b in rows:
        j = int(np.argmax(iou(b, fused))) if len(fused) else -1
        if j >= 0 and iou(b, fused[j:j + 1])[0] > iou_thr:
            members[j].append((ws, b))
            s = np.array([m[0] for m in members[j]])
            fused[j] = (s[:, None] * np.stack([m[1] for m in members[j]])).sum(0) / s.sum()
        else:
            members.append([(ws, b)])
            fused = np.concatenate([fused, b[None]])
    n_models, total = len(weights), weights.sum()
    scores = np.array([sum(m[0] for m in c) / len(c) * min(len(c), n_models) / total for c in members])
    out = np.concatenate([fused, scores[:, None]], 1).astype(np.float32) if members else np.zeros((0, 5), np.float32)
    return out[np.argsort(-out[:, 4], kind="stable")]


def flip_back(dets, width):
    """Boxes found on the horizontally flipped image, in the original image's pixels."""
    d = np.array(dets, np.float32).reshape(-1, 5)
    d[:, [0, 2]] = width - d[:, [2, 0]]
    return d
