"""Person-box teachers for pseudo-labelling (round 7): one module per teacher, all behind
base.Teacher (an image in, [N, 5] person boxes with scores out), an ensemble (weighted box
fusion over the teachers and their horizontally flipped views), and `python -m teachers`
(run, weights, label, report; see README.md)."""
import importlib

# name -> (module, class); imported on use, since each needs its own runtime (TF, OpenCV, Node)
TEACHERS = {
    "voc_ssdlite": ("voc_ssdlite", "VocSsdlite"),
    "coco_ssd": ("coco_ssd", "CocoSsd"),
    "nanodet": ("nanodet", "Nanodet"),
    "movenet": ("movenet", "Movenet"),
}


def make(name):
    if name not in TEACHERS:
        raise KeyError(f"unknown teacher {name!r} (have {', '.join(TEACHERS)})")
    mod, cls = TEACHERS[name]
    return getattr(importlib.import_module(f"{__name__}.{mod}"), cls)()
