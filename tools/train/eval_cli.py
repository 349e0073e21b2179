#!/usr/bin/env python3
"""Held-out evaluation through the engine itself: runs `gated-ssd detect --no-gate --json` on
the split's images and scores its output with evaluate.py's metrics (AP50, gate, lost to
gating), beside the teacher on the same images. No PyTorch model is involved.

    cargo build --release
    python tools/train/eval_cli.py [--bin target/release/gated-ssd] [--weights weights/person.safetensors]
                                   [--split held] [--out DIR] [--f16 --baseline DIR]

`--f16` runs the engine with f16 storage of feature maps; `--baseline DIR` (a previous run's
--out, e.g. the f32 one) then reports the AP50 differences and every frame whose gate decision
differs at the weights' threshold.
"""
import argparse
import json
import os
import subprocess
import sys

import torch
from safetensors import safe_open

from common import SCRATCH
from evaluate import ap50, auc, choose_threshold, gate_metrics, max_f1

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "gated-ssd"))
    ap.add_argument("--weights", default=os.path.join(ROOT, "weights", "person.safetensors"))
    ap.add_argument("--manifest", default=os.path.join(SCRATCH, "data/manifest.json"))
    ap.add_argument("--teacher", default=os.path.join(SCRATCH, "data/teacher_dets.json"))
    ap.add_argument("--split", default="held")
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "eval_cli"))
    ap.add_argument("--f16", action="store_true", help="f16 storage of feature maps (gated-ssd detect --f16)")
    ap.add_argument("--baseline", help="a previous run's --out directory to compare with")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    items = [it for it in json.load(open(a.manifest)) if it["split"] == a.split]
    out_json = os.path.join(a.out, "detect.json")
    # Every frame through the heads (the ungated detector), gate probabilities reported;
    # the gate's decision is then replayed at any threshold.
    # torchvision's score threshold, explicitly: detect's default is the weights' display score.
    cmd = [a.bin, "detect", "--weights", a.weights, "--no-gate", "--score-threshold", "0.01", "--quiet",
           "--json", out_json]
    if a.f16:
        cmd.append("--f16")
    r = subprocess.run(cmd + [it["path"] for it in items], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"gated-ssd detect failed ({r.returncode}):\n{r.stderr}")
    got = {im["path"]: im for im in json.load(open(out_json))["images"]}
    res = []
    for it in items:
        im = got[it["path"]]
        d = [x for x in im["detections"] if x["label"] == "person"]
        b = torch.tensor([x["box"] for x in d], dtype=torch.float32).reshape(-1, 4)
        s = torch.tensor([x["score"] for x in d], dtype=torch.float32)
        res.append((b, s, im["gate_prob"]))
    tdet = json.load(open(a.teacher))
    tres = []
    for it in items:
        t = torch.tensor(tdet[it["path"]], dtype=torch.float32).reshape(-1, 5)
        t = t[t[:, 4] >= 0.01]
        tres.append((t[:, :4], t[:, 4], float(t[:, 4].max()) if len(t) else 0.0))
    gts = [it["boxes"] for it in items]
    subsets = {"coco128": [i for i, it in enumerate(items) if it["source"] == "coco128"],
               "vtest": [i for i, it in enumerate(items) if it["source"] == "vtest"]}
    with safe_open(a.weights, "pt") as f:
        md = f.metadata() or {}
    meta_thr = float(md["gate_threshold"]) if "gate_threshold" in md else 0.5
    det_score = float(md["score_threshold"]) if "score_threshold" in md else 0.5
    report = {"bin": a.bin, "weights": a.weights, "split": a.split, "n_images": len(items), "f16": a.f16,
              "gate_probs": {it["path"]: r[2] for it, r in zip(items, res)}, "models": {}}
    for name, rr in (("engine (gated-ssd detect)", res), ("teacher", tres)):
        m = {}
        for sub, idx in subsets.items():
            m[f"AP50 {sub}"] = round(ap50([(rr[i][0], rr[i][1]) for i in idx], [gts[i] for i in idx])[0], 4)
        m["frame AUC"] = auc([x[2] for x in rr], [len(g) > 0 for g in gts])
        if rr is res:
            m["max_F1"] = max_f1(rr, gts)
            m["gate"] = gate_metrics(rr, items, meta_thr)
            m["gate_at_det_score"] = gate_metrics(rr, items, meta_thr, det_score)
            m["threshold_for_lost<=1% at det_score"] = choose_threshold(rr, items, min_score=det_score)
        report["models"][name] = m
    json.dump(report, open(os.path.join(a.out, "report.json"), "w"), indent=1)
    e, t = report["models"]["engine (gated-ssd detect)"], report["models"]["teacher"]
    g, gd = e["gate"], e["gate_at_det_score"]
    print(f"{len(items)} {a.split} images through {os.path.relpath(a.bin, ROOT)} with {os.path.relpath(a.weights, ROOT)}")
    print("| model | AP50 coco128 (COCO GT) | AP50 vtest (teacher boxes) | frame AUC |")
    print("| --- | --- | --- | --- |")
    for name, m in report["models"].items():
        print(f"| {name} | {m['AP50 coco128']:.3f} | {m['AP50 vtest']:.3f} | {m['frame AUC']:.3f} |")
    print(f"gate threshold {meta_thr:g}: person frames dispatched {g['person_dispatched']:.3f}, empty skipped "
          f"{g['empty_skipped']:.3f}; lost to gating {g['lost_to_gating']:.4f} ({g['dets05_lost']}/{g['dets05']}) at "
          f"score >= 0.5, {gd['lost_to_gating']:.4f} ({gd['dets05_lost']}/{gd['dets05']}) at score >= {det_score:g}")
    if a.baseline:
        base = json.load(open(os.path.join(a.baseline, "report.json")))
        be = base["models"]["engine (gated-ssd detect)"]
        for sub in subsets:
            k = f"AP50 {sub}"
            print(f"{k}: {e[k]:.4f} here, {be[k]:.4f} baseline, difference {e[k] - be[k]:+.4f}")
        bp = base["gate_probs"]
        flips = [(p, bp[p], q) for p, q in report["gate_probs"].items() if (q > meta_thr) != (bp[p] > meta_thr)]
        dp = max(abs(q - bp[p]) for p, q in report["gate_probs"].items())
        print(f"gate decisions at {meta_thr:g} differing from the baseline: {len(flips)} of {len(items)} "
              f"(largest probability difference {dp:.2e})")
        for p, b0, q in flips:
            print(f"  {p}: baseline {b0:.4f}, here {q:.4f}")
    print(f"wrote {os.path.join(a.out, 'report.json')}")


if __name__ == "__main__":
    main()
