"""The held-out table: every teacher (alone, and with its mirror view fused), the ensemble and
the shipped model through the engine's CLI, on the held-out split's COCO photos (COCO boxes)
and walkway frames (the VOC teacher's boxes, so there AP50 is agreement with that teacher)."""
import json
import os
import subprocess
import sys

import numpy as np

from .ensemble import fuse_cached
from .metrics import ap50, at_score, paired_bootstrap

SUBSETS = ("coco128", "vtest")


def engine_dets(a, items):
    """`gated-ssd detect --no-gate --score-threshold 0.01` on the items (cached in --out), and
    the weights' display score (metadata score_threshold)."""
    from safetensors import safe_open
    with safe_open(a.model, "np") as f:
        md = f.metadata() or {}
    out = os.path.join(a.out, "engine_detect.json")
    if not os.path.exists(out):
        cmd = [a.bin, "detect", "--weights", a.model, "--no-gate", "--score-threshold", "0.01", "--quiet",
               "--json", out] + [it["path"] for it in items]
        r = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if r.returncode != 0:
            sys.exit(f"gated-ssd detect failed ({r.returncode}):\n{r.stderr[-3000:]}")
    with open(out) as f:
        got = {im["path"]: im["detections"] for im in json.load(f)["images"]}
    dets = [np.array([x["box"] + [x["score"]] for x in got[it["path"]] if x["label"] == "person"],
                     np.float32).reshape(-1, 5) for it in items]
    return dets, float(md.get("score_threshold", 0.5))


def rows_of(caches, weights, items, engine):
    rows = {}
    for n, c in caches.items():
        rows[n] = [c[it["path"]] for it in items]
        rows[f"{n} + flip"] = [fuse_cached({n: c}, {n: 1.0}, it["path"]) for it in items]
    rows["ensemble (WBF + flip)"] = [fuse_cached(caches, weights, it["path"]) for it in items]
    rows["shipped (gated-ssd detect)"] = engine
    return rows


def held_out_report(a, items, weights, fill_all):
    os.makedirs(a.out, exist_ok=True)
    caches, _ = fill_all(list(weights), items)
    engine, disp = engine_dets(a, items)
    rows = rows_of(caches, weights, items, engine)
    idx = {s: [i for i, it in enumerate(items) if it["source"] == s] for s in SUBSETS}
    gts = [it["boxes"] for it in items]
    res = {}
    for name, dets in rows.items():
        m = {}
        for s, ix in idx.items():
            d, g = [dets[i] for i in ix], [gts[i] for i in ix]
            rec, mtp, tp, npos = at_score(d, g, disp)
            m[s] = dict(ap50=ap50(d, g), recall=rec, mean_tp_score=mtp, tp=tp, boxes=npos)
        res[name] = m
    ci = idx["coco128"]
    singles = [n for n in rows if n.split(" + ")[0] in caches]  # each teacher, alone and with its flip
    best = max(singles, key=lambda n: res[n]["coco128"]["ap50"])
    plain = max(caches, key=lambda n: res[n]["coco128"]["ap50"])
    pairs = [(best, "ensemble (WBF + flip)"), (plain, "ensemble (WBF + flip)"), ("voc_ssdlite", "ensemble (WBF + flip)"),
             ("ensemble (WBF + flip)", "shipped (gated-ssd detect)")]
    boot = {f"{b} - {a}": paired_bootstrap([rows[a][i] for i in ci], [rows[b][i] for i in ci], [gts[i] for i in ci])
            for a, b in pairs}
    rep = dict(display_score=disp, weights=weights, n_images=len(items), metrics=res, bootstrap_coco128=boot,
               best_single=best, counts={s: len(ix) for s, ix in idx.items()})
    with open(os.path.join(a.out, "report.json"), "w") as f:
        json.dump(rep, f, indent=1)
    md = table(rep)
    with open(os.path.join(a.out, "report.md"), "w") as f:
        f.write(md)
    print(md + f"wrote {a.out}/report.md, report.json")


def table(rep):
    d = rep["display_score"]
    head = (f"| model | AP50 COCO held ({rep['counts']['coco128']} photos) | recall at {d:g}, COCO | "
            f"mean TP score, COCO | AP50 walkway ({rep['counts']['vtest']} frames, vs VOC teacher) | "
            f"recall at {d:g}, walkway | mean TP score, walkway |")
    lines = [head, "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, m in rep["metrics"].items():
        c, v = m["coco128"], m["vtest"]
        lines.append(f"| {name} | {c['ap50']:.3f} | {c['recall']:.3f} ({c['tp']}/{c['boxes']}) | "
                     f"{c['mean_tp_score']:.2f} | {v['ap50']:.3f} | {v['recall']:.3f} ({v['tp']}/{v['boxes']}) | "
                     f"{v['mean_tp_score']:.2f} |")
    lines.append("")
    lines.append(f"Paired bootstrap of the COCO AP50 difference (2000 resamples of the {rep['counts']['coco128']} "
                 "photos): 5th / 50th /\n95th percentile, share of resamples where the first is better:")
    lines.append("")
    for k, b in rep["bootstrap_coco128"].items():
        lines.append(f"- {k}: {b['p5']:+.3f} / {b['p50']:+.3f} / {b['p95']:+.3f}, {100 * b['b_better']:.0f} %")
    return "\n".join(lines) + "\n\n"
