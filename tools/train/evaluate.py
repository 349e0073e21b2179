"""Evaluate gated-SSD weights and the teacher on the HELD-OUT split; write report.md/.json, pr.png
(precision-recall) and gate.png (every frame's gate probability).

  python evaluate.py --model lite0=weights/person.safetensors --model b0=/path/final.pt --out weights/eval

Metrics: VOC-style AP50 (all-point interpolation) for person on coco128-held (real COCO boxes),
also on vtest-held against teacher boxes (score >= 0.5; agreement, favours the teacher).
Gate (all held-out frames; "person frame" = has >= 1 box): share of person frames dispatched
(p > thr), share of empty frames skipped (p <= thr), and detections lost to gating = among the
ungated detector's detections with score >= 0.5, the share on frames the gate skips. The same
with the threshold chosen on one half of the split and measured on the other (`cross_fitted`).
Also "person boxes lost": among the labelled person boxes the ungated detector finds (a detection
scoring >= s matched at IoU 0.5), the share on skipped frames. Unlike "detections lost", it does
not count false positives on empty frames, which a skip removes rather than loses.
"""
import argparse
import json
import os
import time

import numpy as np
import torch
from PIL import Image
from torchvision.ops import box_iou
from tqdm import tqdm

from common import SCRATCH, build, gated_infer, load_state, widths
from teachers.metrics import ap_curve as ap_of
from teachers.metrics import at_score


PAUSE = os.environ.get("TRAIN_PAUSE_FILE", "/work/scratch/PAUSE")


def pause():
    while os.path.exists(PAUSE):  # someone is taking benchmark measurements
        time.sleep(5)


def load_model(path):
    sd, meta = load_state(path)
    m = build(meta["arch"], **widths(sd))
    m.load_state_dict(sd, strict=False)
    return m.eval(), meta


def matches(dets, gts):
    """(score, 1 if a true positive at IoU 0.5 else 0) for every detection, VOC-style greedy
    matching per image in score order; and the number of ground-truth boxes."""
    recs, npos = [], sum(len(g) for g in gts)
    for (b, s), g in zip(dets, gts):
        g = torch.as_tensor(g, dtype=torch.float32).reshape(-1, 4)
        order = torch.argsort(s, descending=True)
        b, s = b[order], s[order]
        used = torch.zeros(len(g), dtype=torch.bool)
        iou = box_iou(b, g) if len(g) and len(b) else None
        for i in range(len(b)):
            tp = 0
            if iou is not None:
                v, j = iou[i].max(0)
                if v >= 0.5 and not used[j]:
                    used[j], tp = True, 1
            recs.append((float(s[i]), tp))
    return recs, npos


def ap50(dets, gts):
    """dets: list per image of (boxes [N,4], scores [N]); gts: list of [M,4]. VOC all-point AP."""
    return ap_of(*matches(dets, gts))


def paired_bootstrap(res_a, res_b, gts, n=2000, seed=0):
    """AP50(b) - AP50(a) over `n` resamples of the images (the same images for both models):
    (5th, 50th, 95th percentile, share of resamples where b is better). On 43 images one
    photo with many people moves AP50 by a few hundredths; this says whether a gain is more."""
    rng = np.random.default_rng(seed)
    per = [[matches([r[i]], [gts[i]]) for i in range(len(gts))] for r in (res_a, res_b)]  # matching is per image
    d = []
    for _ in range(n):
        ix = rng.integers(0, len(gts), len(gts))
        a_, b_ = ([x for i in ix for x in p[i][0]] for p in per)
        npos = sum(per[0][i][1] for i in ix)
        d.append(ap_of(b_, npos)[0] - ap_of(a_, npos)[0])
    d = np.array(d)
    return dict(p5=float(np.percentile(d, 5)), p50=float(np.percentile(d, 50)), p95=float(np.percentile(d, 95)),
                b_better=float((d > 0).mean()), resamples=n)


def found_boxes(res, items, min_score):
    """Per frame, how many labelled person boxes the ungated detector finds: detections scoring
    >= `min_score`, greedily matched in score order at IoU 0.5 (as `matches`)."""
    out = []
    for (b, s, *_), it in zip(res, items):
        k = s >= min_score
        recs, _ = matches([(b[k], s[k])], [it["boxes"]])
        out.append(sum(tp for _, tp in recs))
    return np.array(out, dtype=np.int64)


def gate_metrics(res, items, thr, min_score=0.5, found=None, early=None):
    """Dispatch shares at gate threshold `thr`, and the share of the ungated detector's
    detections scoring >= `min_score` that fall on skipped frames ("lost to gating"); with
    `found` (`found_boxes` at the same score) also the person boxes found that are lost. With
    `early` (the early gate's threshold), the cascade: a frame is dispatched when both gates
    pass it, and the frames leaving at the early gate are counted too."""
    person = np.array([len(it["boxes"]) > 0 for it in items])
    p = np.array([r[2] for r in res])
    disp = p > thr
    if early is not None:
        on = np.array([r[3] for r in res]) > early
        disp &= on
    n05 = np.array([int((r[1] >= min_score).sum()) for r in res])
    lost = n05[~disp].sum() / max(1, n05.sum())
    lost_p = n05[~disp & person].sum()
    out = dict(threshold=thr, min_score=min_score, person_frames=int(person.sum()), empty_frames=int((~person).sum()),
               person_dispatched_n=int(disp[person].sum()), empty_skipped_n=int((~disp[~person]).sum()),
               person_dispatched=float(disp[person].mean()) if person.any() else None,
               empty_skipped=float((~disp[~person]).mean()) if (~person).any() else None,
               dets05=int(n05.sum()), dets05_lost=int(n05[~disp].sum()), lost_to_gating=float(lost),
               dets05_lost_on_person_frames=int(lost_p))
    if found is not None:
        out.update(boxes_found=int(found.sum()), boxes_found_lost=int(found[~disp].sum()))
    if early is not None:
        out.update(early_threshold=early, empty_early_exit_n=int((~on[~person]).sum()),
                   person_early_exit_n=int((~on[person]).sum()),
                   empty_early_exit=float((~on[~person]).mean()) if (~person).any() else None)
    return out


def max_f1(res, gts):
    """Score threshold (grid 0.05) with the best F1 over all boxes of the split (IoU 0.5).
    Greedy matching goes in score order, so the matches above a threshold do not depend on
    the detections below it."""
    recs, npos = matches([(r[0], r[1]) for r in res], gts)
    scores, tps = np.array([r[0] for r in recs]), np.array([r[1] for r in recs])
    best = dict(f1=0.0, score=0.5, precision=0.0, recall=0.0)
    for t in np.arange(0.05, 0.96, 0.05):
        k = scores >= t
        tp = int(tps[k].sum())
        p, r = tp / max(1, int(k.sum())), tp / max(1, npos)
        f = 2 * p * r / max(1e-9, p + r)
        if f > best["f1"]:
            best = dict(f1=f, score=round(float(t), 2), precision=p, recall=r)
    return best


def auc(scores, labels):
    s, y = np.asarray(scores), np.asarray(labels).astype(bool)
    pos, neg = s[y], s[~y]
    if not len(pos) or not len(neg):
        return None
    return float(((pos[:, None] > neg[None]).sum() + 0.5 * (pos[:, None] == neg[None]).sum()) / (len(pos) * len(neg)))


def at_display_score(res, gts, idx, score):
    """Recall, mean score of the true positives, true positives and labelled boxes of the frames
    `idx`, counting the ungated detections >= `score` (teachers/metrics.py's at_score)."""
    dets = [np.concatenate([np.asarray(res[i][0]).reshape(-1, 4), np.asarray(res[i][1]).reshape(-1, 1)], 1)
            for i in idx]
    return dict(zip(("recall", "mean_tp_score", "tp", "boxes"), at_score(dets, [np.asarray(gts[i]) for i in idx], score)))


def choose_threshold(res, items, max_lost=0.01, min_score=0.5):
    """Largest threshold (grid 0.005) whose detections-lost share is <= max_lost."""
    best = 0.0
    for t in np.arange(0.0, 1.0, 0.005):
        if gate_metrics(res, items, float(t), min_score)["lost_to_gating"] <= max_lost:
            best = float(t)
        else:
            break
    return round(best, 3)


def choose_early(res, items, thr, det_score, max_lost=0.01):
    """Largest early-gate threshold (grid 0.005) at which the cascade (gate threshold `thr`)
    loses <= max_lost of the detections >= 0.5 and >= det_score: the gate's own rule."""
    best = 0.0
    for t in np.arange(0.0, 1.0, 0.005):
        if all(gate_metrics(res, items, thr, ms, early=float(t))["lost_to_gating"] <= max_lost
               for ms in (0.5, det_score)):
            best = float(t)
        else:
            break
    return round(best, 3)


def two_folds(items):
    """Two halves of the split for choosing a threshold on one and measuring it on the other:
    the vtest frames as two contiguous halves (neighbouring video frames are near copies), every
    other source's photos alternately within (source, has a person), so both halves hold person
    and empty frames of every source."""
    fold, seen = [0] * len(items), {}
    vt = [i for i, it in enumerate(items) if it["source"] == "vtest"]
    for j, i in enumerate(vt):
        fold[i] = int(2 * j >= len(vt))
    for i, it in enumerate(items):
        if it["source"] != "vtest":
            key = (it["source"], len(it["boxes"]) > 0)
            fold[i] = seen.get(key, 0) % 2
            seen[key] = seen.get(key, 0) + 1
    return fold


def cross_fitted(res, items, det_score, found=None):
    """The gate threshold chosen as for the shipped file (the largest losing <= 1 % of the
    detections scoring >= 0.5 and >= `det_score`), but on one half of the split, and measured
    on the other half; both ways, counts pooled. An estimate of the gate figures free of the
    choice being made on the frames it is measured on. `found`: `found_boxes` at `det_score`,
    if the caller has it."""
    fold = two_folds(items)
    found = found_boxes(res, items, det_score) if found is None else found
    out = dict(thresholds=[], person=0, person_dispatched=0, empty=0, empty_skipped=0, dets05=0, dets05_lost=0,
               dets_ds=0, dets_ds_lost=0, det_score=det_score, boxes_found=0, boxes_found_lost=0)
    for f in (0, 1):
        tune = [i for i in range(len(items)) if fold[i] != f]
        test = [i for i in range(len(items)) if fold[i] == f]
        sub = lambda idx: ([res[i] for i in idx], [items[i] for i in idx])
        t = min(choose_threshold(*sub(tune)), choose_threshold(*sub(tune), min_score=det_score))
        g5, gd = gate_metrics(*sub(test), t), gate_metrics(*sub(test), t, det_score, found[test])
        out["thresholds"].append(t)
        out["person"] += g5["person_frames"]
        out["empty"] += g5["empty_frames"]
        out["person_dispatched"] += g5["person_dispatched_n"]
        out["empty_skipped"] += g5["empty_skipped_n"]
        out["dets05"] += g5["dets05"]
        out["dets05_lost"] += g5["dets05_lost"]
        out["dets_ds"] += gd["dets05"]
        out["dets_ds_lost"] += gd["dets05_lost"]
        out["boxes_found"] += gd["boxes_found"]
        out["boxes_found_lost"] += gd["boxes_found_lost"]
    return out


def gate_figure(allres, report, items, path):
    """One strip per model: the gate probability of each held-out frame, person frames above and
    empty frames below, on a logit axis (the decisions happen near both ends); dot size grows with
    the frame's detections at the display score, so the frames a skip would cost stand out."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = [n for n, r in report["models"].items() if "gate" in r]
    person = np.array([len(it["boxes"]) > 0 for it in items])
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 0.6 + 1.25 * len(names)), sharex=True, squeeze=False)
    rng = np.random.default_rng(0)
    for ax, name in zip(axes[:, 0], names):
        r, res = report["models"][name], allres[name]
        g, ds = r["gate"], r["gate_at_det_score"]["min_score"]
        p = np.clip([x[2] for x in res], 1e-4, 1 - 1e-4)
        n = np.array([int((x[1] >= ds).sum()) for x in res])
        for lab, y0, color in ((True, 1, "tab:green"), (False, 0, "tab:red")):
            k = person == lab
            ax.scatter(p[k], y0 + rng.uniform(-0.3, 0.3, k.sum()), s=6 + 5 * np.minimum(n[k], 12), c=color,
                       alpha=0.55, edgecolors="none")
        ax.axvline(min(max(g["threshold"], 1e-4), 1 - 1e-4), color="k", lw=1)
        ax.set_yticks([0, 1], [f"empty ({g['empty_frames']})", f"person ({g['person_frames']})"], fontsize=7)
        ax.set_ylim(-0.6, 1.6)
        ax.set_title(f"{name}: threshold {g['threshold']:g}, {100 * g['empty_skipped']:.1f} % of empty frames skipped, "
                     f"{g['person_frames'] - g['person_dispatched_n']} of {g['person_frames']} person frames skipped", fontsize=8)
        ax.grid(alpha=0.3, axis="x")
    ax = axes[-1, 0]
    ax.set_xscale("logit")
    ax.set_xlim(1e-4, 1 - 1e-4)
    ax.set_xlabel("gate p(person)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", action="append", required=True, help="name=path (.safetensors or .pt)")
    ap.add_argument("--manifest", default=os.path.join(SCRATCH, "data/manifest.json"))
    ap.add_argument("--teacher", default=os.path.join(SCRATCH, "data/teacher_dets.json"))
    ap.add_argument("--split", default="held")
    ap.add_argument("--threshold", type=float, default=None, help="gate threshold (default: from metadata, else chosen)")
    ap.add_argument("--early_threshold", type=float, default=None,
                    help="early gate threshold (default: from metadata, else chosen)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--det_score", type=float, default=None,
                    help="also measure 'lost to gating' for detections >= this score (default: the "
                         "model's score_threshold metadata, else its max-F1 score on the split)")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    items = [it for it in json.load(open(a.manifest)) if it["split"] == a.split]
    tdet = json.load(open(a.teacher))
    subsets = {"coco128-held (COCO GT)": [i for i, it in enumerate(items) if it["source"] == "coco128"],
               "vtest-held (teacher boxes)": [i for i, it in enumerate(items) if it["source"] == "vtest"]}
    gts = [it["boxes"] for it in items]
    report = dict(split=a.split, n_images=len(items), models={})
    curves = {}
    tres = []
    for it in items:
        d = torch.tensor(tdet[it["path"]], dtype=torch.float32).reshape(-1, 5)
        d = d[d[:, 4] >= 0.01]
        tres.append((d[:, :4], d[:, 4], float(d[:, 4].max()) if len(d) else 0.0))
    allres = {"teacher": tres}
    for spec in a.model:
        name, path = spec.split("=", 1)
        m, meta = load_model(path)
        cache = os.path.join(a.out, f"dets_{name}.pt")  # raw results, reused if the weights are unchanged
        stamp = (os.path.abspath(path), os.path.getmtime(path), len(items))
        if os.path.exists(cache) and torch.load(cache, weights_only=False)["stamp"] == stamp:
            res = torch.load(cache, weights_only=False)["res"]
        else:
            res = []
            torch.set_num_threads(a.threads)
            for it in tqdm(items, desc=name, mininterval=10):
                pause()
                x = torch.from_numpy(np.asarray(Image.open(it["path"]).convert("RGB")).copy()).permute(2, 0, 1).float() / 255
                res.extend(gated_infer(m, [x]))
            torch.save(dict(stamp=stamp, res=res), cache)
        allres[name] = res
        report["models"][name] = dict(path=path, arch=meta.get("arch"), meta_threshold=meta.get("gate_threshold"),
                                      meta_score=meta.get("score_threshold"),
                                      meta_early=meta.get("early_gate_threshold"))
    for name, res in allres.items():
        r = report["models"].setdefault(name, dict(arch="ssdlite_mobilenet_v2 (TF)"))
        for sub, idx in subsets.items():
            v, rec, prec = ap50([(res[i][0], res[i][1]) for i in idx], [gts[i] for i in idx])
            r[f"AP50 {sub}"] = round(v, 4)
            if sub.startswith("coco"):
                curves[name] = (rec, prec, v)
        labels = [len(g) > 0 for g in gts]
        r["frame AUC (p vs has-person)"] = auc([x[2] for x in res], labels)
        if name != "teacher":
            thr = a.threshold if a.threshold is not None else (
                float(r["meta_threshold"]) if r.get("meta_threshold") else None)
            f1 = max_f1(res, gts)
            r["max_F1"] = f1
            ds = a.det_score if a.det_score is not None else (
                float(r["meta_score"]) if r.get("meta_score") else f1["score"])
            chosen = choose_threshold(res, items)
            chosen_ds = choose_threshold(res, items, min_score=ds)
            r["threshold_for_lost<=1%"] = chosen
            r["threshold_for_lost<=1% at det_score"] = chosen_ds
            thr = min(chosen, chosen_ds) if thr is None else thr
            found_ds = found_boxes(res, items, ds)
            r["gate"] = gate_metrics(res, items, thr, found=found_boxes(res, items, 0.5))
            r["gate_at_det_score"] = gate_metrics(res, items, thr, ds, found_ds)
            r["gate_at_0.5"] = gate_metrics(res, items, 0.5)
            r["gate_cross_fitted"] = cross_fitted(res, items, ds, found_ds)
            r["at_det_score"] = {sub: at_display_score(res, gts, ix, ds) for sub, ix in subsets.items()}
            idx = subsets["coco128-held (COCO GT)"]
            keep = [(res[i][0], res[i][1]) if res[i][2] > thr else (res[i][0][:0], res[i][1][:0]) for i in idx]
            r["AP50 coco128-held gated"] = round(ap50(keep, [gts[i] for i in idx])[0], 4)
            if len(res[0]) > 3 and res[0][3] is not None:  # an early gate: the cascade
                r["early gate AUC"] = auc([x[3] for x in res], labels)
                r["early_threshold_for_lost<=1%"] = choose_early(res, items, thr, ds)
                te = a.early_threshold if a.early_threshold is not None else (
                    float(r["meta_early"]) if r.get("meta_early") else r["early_threshold_for_lost<=1%"])
                r["cascade"] = gate_metrics(res, items, thr, found=found_boxes(res, items, 0.5), early=te)
                r["cascade_at_det_score"] = gate_metrics(res, items, thr, ds, found_ds, early=te)
    names = [n for n in report["models"] if n != "teacher"]
    idx = subsets["coco128-held (COCO GT)"]
    for name in names[1:]:  # each model against the first one named
        ra, rb = ([(allres[n][i][0], allres[n][i][1]) for i in idx] for n in (names[0], name))
        report["models"][name]["AP50 coco128-held minus " + names[0]] = paired_bootstrap(ra, rb, [gts[i] for i in idx])
    json.dump(report, open(os.path.join(a.out, "report.json"), "w"), indent=1)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    plt.figure(figsize=(5, 4))
    for name, (rec, prec, v) in curves.items():
        plt.plot(rec, prec, label=f"{name} AP50={v:.3f}")
    plt.xlabel("recall")
    plt.ylabel("precision")
    plt.title("person, coco128 held-out (IoU 0.5)")
    plt.xlim(0, 1)
    plt.ylim(0, 1.02)
    plt.grid(alpha=0.3)
    plt.legend()
    plt.tight_layout()
    plt.savefig(os.path.join(a.out, "pr.png"), dpi=100)
    gate_figure(allres, report, items, os.path.join(a.out, "gate.png"))
    L = [f"# Held-out evaluation ({len(items)} images: coco128-held {len(subsets['coco128-held (COCO GT)'])}, "
         f"vtest frames 650-794, {len(items) - sum(len(v) for v in subsets.values())} person-free/other photos)", "",
         "| model | arch | AP50 coco128-held (COCO GT) | AP50 coco128-held, gated | AP50 vtest-held (vs teacher) | frame AUC |",
         "| --- | --- | --- | --- | --- | --- |"]
    for name, r in report["models"].items():
        L.append(f"| {name} | {r.get('arch')} | {r['AP50 coco128-held (COCO GT)']:.3f} | "
                 f"{r.get('AP50 coco128-held gated', float('nan')):.3f} | {r['AP50 vtest-held (teacher boxes)']:.3f} | "
                 f"{(r['frame AUC (p vs has-person)'] or float('nan')):.3f} |")
    L += ["", "Frame AUC: gate probability (teacher: its max detection score) vs 'frame has a person'.", "",
          "| model | gate threshold | person frames dispatched | empty frames skipped | detections (score>=0.5) lost to gating | of which on person frames | person boxes found, lost | threshold giving lost<=1% |",
          "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in report["models"].items():
        if "gate" in r:
            g = r["gate"]
            L.append(f"| {name} | {g['threshold']} | {g['person_dispatched']:.3f} ({g['person_frames']}) | "
                     f"{g['empty_skipped']:.3f} ({g['empty_frames']}) | {g['lost_to_gating']:.4f} "
                     f"({g['dets05_lost']}/{g['dets05']}) | {g['dets05_lost_on_person_frames']} | "
                     f"{g['boxes_found_lost']}/{g['boxes_found']} | {r['threshold_for_lost<=1%']} |")
            g = r["gate_at_det_score"]
            L.append(f"| {name}, detections >= {g['min_score']:g} | {g['threshold']} | {g['person_dispatched']:.3f} | "
                     f"{g['empty_skipped']:.3f} | {g['lost_to_gating']:.4f} ({g['dets05_lost']}/{g['dets05']}) | "
                     f"{g['dets05_lost_on_person_frames']} | {g['boxes_found_lost']}/{g['boxes_found']} | "
                     f"{r['threshold_for_lost<=1% at det_score']} |")
    if any("cascade" in r for r in report["models"].values()):
        L += ["", "Cascade: a frame is dispatched when the early gate (features.5) and the gate both pass it; "
              "frames the early gate stops skip features.6..8 too.", "",
              "| model | early gate AUC | early threshold (chosen: lost <= 1 %) | empty frames leaving early | "
              "person frames leaving early | empty frames skipped | detections >= 0.5 lost | "
              "detections >= det_score lost | person boxes found, lost |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for name, r in report["models"].items():
            if "cascade" in r:
                c, d = r["cascade"], r["cascade_at_det_score"]
                L.append(f"| {name} | {r['early gate AUC']:.3f} | {c['early_threshold']:g} "
                         f"({r['early_threshold_for_lost<=1%']:g}) | {c['empty_early_exit']:.3f} "
                         f"({c['empty_early_exit_n']}/{c['empty_frames']}) | {c['person_early_exit_n']}/{c['person_frames']} | "
                         f"{c['empty_skipped']:.3f} | {c['lost_to_gating']:.4f} ({c['dets05_lost']}/{c['dets05']}) | "
                         f"{d['lost_to_gating']:.4f} ({d['dets05_lost']}/{d['dets05']}, >= {d['min_score']:g}) | "
                         f"{d['boxes_found_lost']}/{d['boxes_found']} |")
    L += ["", "Threshold chosen on one half of the split and measured on the other (two folds: vtest frames "
          "as contiguous halves, other photos alternately per source and label; counts pooled):", "",
          "| model | thresholds used on fold A, B (each chosen on the other) | person frames dispatched | empty frames skipped | "
          "detections >= 0.5 lost | detections >= det_score lost | person boxes found (>= det_score), lost |",
          "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in report["models"].items():
        if "gate_cross_fitted" in r:
            c = r["gate_cross_fitted"]
            L.append(f"| {name} | {c['thresholds'][0]:g}, {c['thresholds'][1]:g} | "
                     f"{c['person_dispatched'] / max(1, c['person']):.3f} ({c['person_dispatched']}/{c['person']}) | "
                     f"{c['empty_skipped'] / max(1, c['empty']):.3f} ({c['empty_skipped']}/{c['empty']}) | "
                     f"{c['dets05_lost'] / max(1, c['dets05']):.4f} ({c['dets05_lost']}/{c['dets05']}) | "
                     f"{c['dets_ds_lost'] / max(1, c['dets_ds']):.4f} ({c['dets_ds_lost']}/{c['dets_ds']}, "
                     f">= {c['det_score']:g}) | {c['boxes_found_lost']}/{c['boxes_found']} |")
    L += ["", "Best F1 over all held-out person boxes (IoU 0.5, score grid 0.05): " + ", ".join(
        f"{n} {r['max_F1']['f1']:.3f} at score {r['max_F1']['score']:g} (P {r['max_F1']['precision']:.3f}, "
        f"R {r['max_F1']['recall']:.3f})" for n, r in report["models"].items() if "max_F1" in r)]
    L += ["", "Recall and mean score of the true positives at the display score (detections >= det_score, "
          "IoU 0.5, ungated): " + "; ".join(
              f"{n} (>= {r['gate_at_det_score']['min_score']:g}): " + ", ".join(
                  f"{sub.split(' ')[0]} R {v['recall']:.3f} ({v['tp']}/{v['boxes']}), mean TP score {v['mean_tp_score']:.2f}"
                  for sub, v in r["at_det_score"].items()) for n, r in report["models"].items() if "at_det_score" in r)]
    for name in names[1:]:
        b = report["models"][name]["AP50 coco128-held minus " + names[0]]
        L += ["", f"AP50 coco128-held, {name} minus {names[0]}, paired bootstrap over the {len(idx)} images "
              f"({b['resamples']} resamples): median {b['p50']:+.3f}, 90 % interval [{b['p5']:+.3f}, {b['p95']:+.3f}], "
              f"{name} better in {100 * b['b_better']:.0f} % of resamples"]
    L += ["", "![PR](pr.png)", "",
          "Gate probability of every held-out frame (dot size: the ungated detector's detections at the "
          "model's display score; line: the gate threshold, frames left of it are skipped):", "",
          "![gate](gate.png)", ""]
    open(os.path.join(a.out, "report.md"), "w").write("\n".join(L))
    print("\n".join(L))


if __name__ == "__main__":
    main()
