"""python/examples/six_cam.py writes one annotated PNG per camera, at the frame's size, with
boxes drawn where the detector found people."""

import importlib.util

import numpy as np
from PIL import Image


def test_six_cam_example_writes_annotated_frames(det, repo, six_cam_frames, tmp_path):
    spec = importlib.util.spec_from_file_location("six_cam", repo / "python/examples/six_cam.py")
    six_cam = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(six_cam)
    six_cam.annotate(det, six_cam_frames, tmp_path)
    results = det.detect(six_cam_frames)
    for i, (src, f) in enumerate(zip(six_cam_frames, results)):
        out = Image.open(tmp_path / f"cam{i}.png").convert("RGB")
        orig = Image.open(src).convert("RGB")
        assert out.size == orig.size
        # The banner is drawn on every frame; boxes change pixels below it only where found.
        a, b = np.asarray(out)[30:], np.asarray(orig)[30:]
        assert np.any(a != b) == (len(f) > 0), f"cam{i}: {len(f)} detections"
