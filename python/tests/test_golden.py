"""The package agrees with the PyTorch model (tools/gated_ssd/model.py) on the shipped golden.

tests/fixtures/golden_shipped.safetensors holds torchvision's float64 outputs of the shipped
weights on four real frames (tools/fixtures/make_shipped_golden.py). As in tests/golden.rs:
gate logits, raw loc and conf within 5e-4 of the tensor's scale (max |ours - torch| /
max |torch|), every frame dispatched.
"""

import json

import numpy as np
from PIL import Image
from safetensors import safe_open

TOL = 5e-4


def scaled_error(ours, torch):
    ours, torch = np.asarray(ours, np.float64), np.asarray(torch, np.float64)
    assert ours.shape == torch.shape, (ours.shape, torch.shape)
    return float(np.abs(ours - torch).max() / max(np.abs(torch).max(), 1e-30))


def test_raw_matches_torchvision(det, repo):
    path = repo / "tests/fixtures/golden_shipped.safetensors"
    with safe_open(str(path), framework="np") as g:
        names = json.loads(g.metadata()["images"])
        golden = {k: g.get_tensor(k) for k in ("gate_logits", "loc", "conf")}
    # PNGs through PIL: the numpy input path (PNG decodes identically everywhere).
    frames = [np.asarray(Image.open(repo / "tests/fixtures/images" / n).convert("RGB")) for n in names]
    raw = det.raw(frames, force_dispatch=[True] * len(frames))
    assert raw.frame_index.tolist() == list(range(len(frames)))
    assert all(f.ok and f.dispatched for f in raw.frames)
    for name, ours in (("gate_logits", raw.gate_logits), ("loc", raw.loc), ("conf", raw.conf)):
        e = scaled_error(ours, golden[name])
        print(f"{name}: scaled error {e:.2e} (tolerance {TOL:.0e})")
        assert e <= TOL, f"{name}: scaled error {e:.3e} exceeds {TOL:.0e}"
    # The per-frame gate values are the raw logits' softmax.
    for f, l in zip(raw.frames, raw.gate_logits):
        assert f.gate_logits == (float(l[0]), float(l[1]))
        assert abs(f.gate_prob - 1 / (1 + np.exp(l[0] - l[1]))) <= 1e-6


def test_raw_without_forcing_follows_the_gate(det, repo, six_cam_frames):
    raw = det.raw([str(p) for p in six_cam_frames])
    dispatched = [i for i, f in enumerate(raw.frames) if f.dispatched]
    assert raw.frame_index.tolist() == dispatched
    assert raw.loc.shape == (len(dispatched), raw.loc.shape[1], 4)
    assert raw.conf.shape == (len(dispatched), raw.loc.shape[1], len(det.classes))
    assert raw.gate_logits.shape == (6, 2) and raw.gate_logits.dtype == np.float32
