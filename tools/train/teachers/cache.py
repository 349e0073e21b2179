"""Each teacher's detections, computed once per image and view: one JSON file per teacher,
$TRAIN_SCRATCH/teachers/cache/NAME.json, keyed by image path (and PATH|flip for the mirrored
view, with boxes already mapped back). Work already cached is skipped."""
import json
import os
import time

import numpy as np

from .base import SCRATCH, load_rgb
from .wbf import flip_back

CACHE_DIR = os.environ.get("TEACHERS_CACHE", os.path.join(SCRATCH, "teachers/cache"))
FLIP = "|flip"


def path_of(name):
    return os.path.join(CACHE_DIR, f"{name}.json")


def load(name):
    p = path_of(name)
    if not os.path.exists(p):
        return {}
    with open(p) as f:
        return {k: np.asarray(v, np.float32).reshape(-1, 5) for k, v in json.load(f).items()}


def save(name, cache):
    os.makedirs(CACHE_DIR, exist_ok=True)
    tmp = path_of(name) + ".tmp"
    with open(tmp, "w") as f:
        json.dump({k: np.round(v.astype(np.float64), 4).tolist() for k, v in cache.items()}, f)
    os.replace(tmp, path_of(name))  # a killed run leaves the last complete file


def fill(teacher, paths, flip=True, chunk=64, log=print):
    """Run `teacher` on every path (and its mirror image with `flip`) not yet cached; saves after
    each chunk. Returns the cache and the images per second of the work done."""
    cache = load(teacher.name)
    todo = [(p, f) for p in paths for f in ((False, True) if flip else (False,)) if p + (FLIP if f else "") not in cache]
    t0, done = time.time(), 0
    for i in range(0, len(todo), chunk):
        part = todo[i:i + chunk]
        rgbs = [load_rgb(p) for p, _ in part]
        views = [np.ascontiguousarray(r[:, ::-1]) if f else r for r, (_, f) in zip(rgbs, part)]
        for (p, f), r, d in zip(part, rgbs, teacher.detect_many(views)):
            cache[p + (FLIP if f else "")] = flip_back(d, r.shape[1]) if f else d
        done += len(part)
        save(teacher.name, cache)
        log(f"{teacher.name}: {done}/{len(todo)} views, {done / (time.time() - t0):.2f}/s")
    rate = done / (time.time() - t0) if done else float("nan")
    return cache, rate
