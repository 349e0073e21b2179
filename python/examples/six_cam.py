"""The six-camera demo in Python: the six shipped frames (one per camera of the robot's ring)
through the gated detector as one batch; annotated PNGs in out/six_cam_py/.

    python python/examples/six_cam.py [FRAMES_DIR] [OUT_DIR]
"""

import sys
from pathlib import Path

from PIL import Image, ImageDraw

import gated_ssd

CAMERAS = ["front-left", "front-right", "left", "right", "rear-left", "rear-right"]
FRAMES = Path(__file__).resolve().parents[2] / "examples/six_cam/frames"


def annotate(det, paths, out):
    """Detect in `paths` (one batch), draw each frame's boxes and gate banner into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    for i, (path, f) in enumerate(zip(paths, det.detect(paths))):
        img = Image.open(path).convert("RGB")
        draw = ImageDraw.Draw(img)
        for (x1, y1, x2, y2), score, name in zip(f.boxes.tolist(), f.scores, f.names):
            draw.rectangle((x1, y1, x2, y2), outline=(255, 230, 0), width=3)
            draw.text((x1 + 3, y1 + 2), f"{name} {score:.2f}", fill=(255, 230, 0))
        # A frame the early gate stopped has no gate probability: the gate never ran on it.
        early = f.gate_prob is None and f.early_gate_prob is not None
        state = "dispatched" if f.dispatched else "skipped by early gate" if early else "skipped by gate"
        p = f"early p(person) {f.early_gate_prob:.3f}" if early else f"p(person) {f.gate_prob:.3f}"
        draw.rectangle((0, 0, img.width, 22), fill=(0, 0, 0))
        draw.text((6, 5), f"cam{i} {CAMERAS[i]}: {p}, {state}", fill=(255, 255, 255))
        img.save(out / f"cam{i}.png")
        print(f"cam{i} {CAMERAS[i]:<12} {p}  {state:<22} {len(f)} detections")


if __name__ == "__main__":
    frames = Path(sys.argv[1]) if len(sys.argv) > 1 else FRAMES
    out = Path(sys.argv[2]) if len(sys.argv) > 2 else Path("out/six_cam_py")
    annotate(gated_ssd.Detector(), sorted(frames.glob("cam*.jpg")), out)
