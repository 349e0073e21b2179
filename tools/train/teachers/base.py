"""The interface every teacher has: an image (a path or an HxWx3 uint8 RGB array) in, person
boxes out as a float32 array [N, 5] of (x1, y1, x2, y2, score) in pixels of that image."""
import os

import numpy as np
from PIL import Image

SCRATCH = os.environ.get("TRAIN_SCRATCH", "/work/scratch/train")
MIN_SCORE = 0.01  # what a teacher reports: enough for AP; the consumers threshold further


def load_rgb(image):
    """A path or an array -> HxWx3 uint8 RGB (PIL decodes, as prep_data.py and evaluate.py do)."""
    if isinstance(image, (str, os.PathLike)):
        return np.asarray(Image.open(image).convert("RGB"))
    a = np.asarray(image)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"expected an HxWx3 uint8 RGB array, got {a.dtype} {a.shape}")
    return a


def empty():
    return np.zeros((0, 5), np.float32)


def as_dets(rows):
    """Rows of (x1, y1, x2, y2, score) -> [N, 5] float32, boxes of no area dropped."""
    d = np.asarray(rows, np.float32).reshape(-1, 5)
    return d[(d[:, 2] > d[:, 0]) & (d[:, 3] > d[:, 1])]


class Teacher:
    """A person detector used for labels. Subclasses set `name` and implement `detect`;
    `detect_many` batches where a teacher gains from it (the Node ones start a process)."""
    name = "teacher"

    def detect(self, image):
        raise NotImplementedError

    def detect_many(self, images):
        return [self.detect(im) for im in images]
