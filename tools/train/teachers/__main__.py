"""python -m teachers {run,weights,label,report} (run from tools/train; see README.md)."""
import argparse
import json
import os
import sys
import time

from . import TEACHERS, cache, make
from .base import SCRATCH
from .ensemble import choose_weights, fuse_cached
from .report import held_out_report

MANIFEST = os.path.join(SCRATCH, "data/manifest.json")
WEIGHTS = os.path.join(SCRATCH, "teachers/weights.json")


def items_of(manifest, split, sources=None):
    with open(manifest) as f:
        items = json.load(f)
    return [it for it in items if (split == "all" or it["split"] == split) and (not sources or it["source"] in sources)]


def fill_all(names, items, flip=True):
    """Every teacher's cache filled for `items`; returns {name: cache} and {name: views/s}."""
    caches, rates = {}, {}
    paths = [it["path"] for it in items]
    for n in names:
        have = cache.load(n)
        if all(p in have and (not flip or p + cache.FLIP in have) for p in paths):
            caches[n] = have
            continue
        caches[n], rates[n] = cache.fill(make(n), paths, flip=flip, log=lambda m: print(m, flush=True))
    return caches, rates


def cmd_run(a):
    items = items_of(a.manifest, a.split, a.sources and a.sources.split(","))[:a.limit]
    _, rates = fill_all(a.teachers.split(","), items, flip=not a.no_flip)
    for n, r in rates.items():
        print(f"{n}: {r:.2f} views/s")


def cmd_weights(a):
    items = items_of(a.manifest, "train", ["coco128"])
    caches, _ = fill_all(a.teachers.split(","), items)
    w, rec = choose_weights(caches, items)
    rec.update(teachers=list(caches), items=len(items), split="train", source="coco128")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(rec, f, indent=1)
    for n, ap in rec["members_ap50"].items():
        print(f"{n}: AP50 {ap:.3f} on {len(items)} TRAIN COCO photos, weight {w[n]:.3f}")
    for k, c in rec["candidates"].items():
        print(f"ensemble, weights {k}: AP50 {c['ap50']:.3f}")
    for r in rec["ensemble_pr"][::2]:
        print(f"ensemble >= {r['score']:.2f}: precision {r['precision']:.3f}, recall {r['recall']:.3f}")
    print(f"wrote {a.out}")


def load_weights(path):
    if not os.path.exists(path):
        sys.exit(f"{path} missing: run `python -m teachers weights` first")
    with open(path) as f:
        return json.load(f)["weights"]


def cmd_label(a):
    w = load_weights(a.weights)
    items = items_of(a.manifest, "train")[:a.limit]
    if a.cached_only:  # the longest prefix of the split that every teacher has cached, both views
        have = [cache.load(n) for n in w]
        k = next((i for i, it in enumerate(items) if any(it["path"] not in c or it["path"] + cache.FLIP not in c
                                                          for c in have)), len(items))
        print(f"{k} of {len(items)} TRAIN items cached by every teacher: labelling those")
        items = items[:k]
    t0 = time.time()
    caches, rates = fill_all(list(w), items)
    labels = {}
    for it in items:
        d = fuse_cached(caches, w, it["path"])
        labels[it["path"]] = d[d[:, 4] >= a.min_score].round(3).tolist()
    out = dict(teachers=w, tta="hflip", fusion="wbf iou 0.55", min_score=a.min_score, manifest=a.manifest,
               n_images=len(items), labels=labels)
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(out, f)
    print(f"{len(items)} TRAIN images labelled in {time.time() - t0:.0f} s "
          f"({', '.join(f'{n} {r:.2f} views/s' for n, r in rates.items()) or 'all cached'}); wrote {a.out}")


def main():
    ap = argparse.ArgumentParser(prog="python -m teachers", description=__doc__)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--manifest", default=MANIFEST)
    common.add_argument("--teachers", default=",".join(TEACHERS), help="comma-separated (default: all)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", parents=[common], help="fill the teachers' caches for a split")
    r.add_argument("--split", default="all", choices=("train", "held", "all"))
    r.add_argument("--sources", help="comma-separated manifest sources (default: all)")
    r.add_argument("--limit", type=int, help="only the first N items")
    r.add_argument("--no_flip", action="store_true")
    w = sub.add_parser("weights", parents=[common], help="ensemble weights from AP50 on the TRAINING split's COCO photos")
    w.add_argument("--out", default=WEIGHTS)
    lb = sub.add_parser("label", parents=[common], help="pseudo-label the TRAINING split with the ensemble (cached)")
    lb.add_argument("--weights", default=WEIGHTS)
    lb.add_argument("--out", default=os.path.join(SCRATCH, "labels_r7.json"))
    lb.add_argument("--limit", type=int, help="only the first N items (a measured subset)")
    lb.add_argument("--min_score", type=float, default=0.05)
    lb.add_argument("--cached_only", action="store_true", help="only the items every teacher has cached (no inference)")
    rp = sub.add_parser("report", parents=[common], help="every teacher, the ensemble and the shipped model on the held-out split")
    rp.add_argument("--weights", default=WEIGHTS)
    rp.add_argument("--bin", default=os.path.join(os.path.dirname(__file__), "../../../target/release/gated-ssd"))
    rp.add_argument("--model", default=os.path.join(os.path.dirname(__file__), "../../../weights/person.safetensors"))
    rp.add_argument("--out", default=os.path.join(SCRATCH, "teachers/report"))
    a = ap.parse_args()
    if a.cmd == "report":
        held_out_report(a, items_of(a.manifest, "held"), load_weights(a.weights), fill_all)
    else:
        dict(run=cmd_run, weights=cmd_weights, label=cmd_label)[a.cmd](a)


if __name__ == "__main__":
    main()
