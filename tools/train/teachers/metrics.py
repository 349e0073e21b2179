"""Held-out metrics in numpy, the same definitions as tools/train/evaluate.py (which needs
PyTorch): VOC AP50 with all-point interpolation and greedy matching in score order per image;
recall at a score (share of labelled boxes matched by a detection scoring >= it); and the mean
score of the true positives at that score."""
import numpy as np

from .wbf import iou


def matches(dets, gts):
    """dets: per image an [N, 5] array; gts: per image [M, 4]. (score, tp) per detection, and
    the number of labelled boxes."""
    recs, npos = [], sum(len(g) for g in gts)
    for d, g in zip(dets, gts):
        d = np.asarray(d, np.float64).reshape(-1, 5)
        g = np.asarray(g, np.float64).reshape(-1, 4)
        d = d[np.argsort(-d[:, 4], kind="stable")]
        used = np.zeros(len(g), bool)
        for r in d:
            tp = 0
            if len(g):
                v = iou(r[:4], g)
                j = int(np.argmax(v))
                if v[j] >= 0.5 and not used[j]:
                    used[j], tp = True, 1
            recs.append((float(r[4]), tp))
    return recs, npos


def ap_curve(recs, npos):
    """VOC all-point AP of (score, is_tp) records against `npos` labelled boxes, with the
    recall and precision curves (evaluate.py uses this one too: it is free of torch)."""
    recs = sorted(recs, key=lambda r: -r[0])
    if not recs or npos == 0:
        return 0.0, np.zeros(0), np.zeros(0)
    tp = np.cumsum([r[1] for r in recs])
    fp = np.cumsum([1 - r[1] for r in recs])
    rec, prec = tp / npos, tp / np.maximum(tp + fp, 1e-9)
    mrec = np.concatenate([[0], rec, [1]])
    mpre = np.concatenate([[0], prec, [0]])
    for i in range(len(mpre) - 2, -1, -1):
        mpre[i] = max(mpre[i], mpre[i + 1])
    idx = np.where(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1])), rec, prec


def ap_of(recs, npos):
    return ap_curve(recs, npos)[0]


def ap50(dets, gts):
    return ap_of(*matches(dets, gts))


def at_score(dets, gts, score):
    """(recall, mean score of the true positives, true positives, labelled boxes) counting only
    detections scoring >= score. Greedy matching goes in score order, so the matches above a
    score do not depend on the detections below it."""
    recs, npos = matches(dets, gts)
    tps = [s for s, tp in recs if tp and s >= score]
    return (len(tps) / npos if npos else float("nan"), float(np.mean(tps)) if tps else float("nan"), len(tps), npos)


def paired_bootstrap(dets_a, dets_b, gts, n=2000, seed=0):
    """AP50(b) - AP50(a) over `n` resamples of the images, the same for both (as evaluate.py):
    5th, 50th, 95th percentile and the share of resamples where b is better."""
    rng = np.random.default_rng(seed)
    per = [[matches([d[i]], [gts[i]]) for i in range(len(gts))] for d in (dets_a, dets_b)]
    diff = []
    for _ in range(n):
        ix = rng.integers(0, len(gts), len(gts))
        npos = sum(per[0][i][1] for i in ix)
        a_, b_ = ([r for i in ix for r in p[i][0]] for p in per)
        diff.append(ap_of(b_, npos) - ap_of(a_, npos))
    diff = np.array(diff)
    return dict(p5=float(np.percentile(diff, 5)), p50=float(np.percentile(diff, 50)),
                p95=float(np.percentile(diff, 95)), b_better=float((diff > 0).mean()), resamples=n)


PR_SCORES = tuple(round(0.05 * k, 2) for k in range(1, 20))


def pr_table(dets, gts, scores=PR_SCORES):
    """Precision and recall counting only detections >= s, for each s (IoU 0.5, greedy)."""
    recs, npos = matches(dets, gts)
    s = np.array([r[0] for r in recs])
    tp = np.array([r[1] for r in recs])
    out = []
    for t in scores:
        k = s >= t
        out.append(dict(score=t, precision=float(tp[k].sum() / max(1, k.sum())), recall=float(tp[k].sum() / max(1, npos))))
    return out
