"""The package reproduces the CLI's JSON (`gated-ssd detect --json -`) on the shipped frames.

Both run the same engine on the same adapter with the same batch of decoded files, so the
tolerances are tight: gate probabilities and scores within 1e-6, box corners within 1e-4 px
(the JSON holds f32 values printed to round-trip). A file that is not an image is in the
batch to check that it costs only its own result, in both.
"""

import json
import os
import subprocess

import numpy as np
import pytest

import gated_ssd


def cli_binary(repo):
    exe = os.environ.get("GATED_SSD_CLI") or str(repo / "target/release/gated-ssd")
    if not os.path.isfile(exe):
        pytest.fail(f"{exe} not found: build it with `cargo build --release --bin gated-ssd` (or set GATED_SSD_CLI)")
    return exe


def test_detect_matches_cli_json(det, repo, six_cam_frames, tmp_path):
    assert len(six_cam_frames) == 6
    broken = tmp_path / "not_an_image.jpg"
    broken.write_bytes(b"this is not a JPEG")
    paths = [str(p) for p in six_cam_frames[:3]] + [str(broken)] + [str(p) for p in six_cam_frames[3:]]
    score = det.score_threshold
    cmd = [cli_binary(repo), "detect", "--weights", det.weights, "--score-threshold", repr(score), "--json", "-", *paths]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert run.returncode == 1, f"one image fails, so exit status 1; stderr:\n{run.stderr}"
    cli = json.loads(run.stdout)["images"]
    ours = det.detect(paths)
    assert len(cli) == len(ours) == 7

    for i, (c, f) in enumerate(zip(cli, ours)):
        assert c["path"] == paths[i]
        if i == 3:
            assert "error" in c
            assert isinstance(f.error, gated_ssd.ImageError) and not f.ok
            assert f.error.path == paths[i] and f.error.index == 3
            assert str(broken) in str(f.error)
            continue
        assert f.ok, f.error
        assert (f.width, f.height) == (c["width"], c["height"])
        assert f.dispatched == c["dispatched"], f"{paths[i]}: gate decision"
        for mine, cli in ((f.gate_prob, c["gate_prob"]), (f.early_gate_prob, c.get("early_gate_prob"))):
            # None: the gate did not run on it (the early gate stopped it), or there is none.
            assert (mine is None) == (cli is None) and (mine is None or abs(mine - cli) <= 1e-6), paths[i]
        assert len(f) == len(c["detections"]), f"{paths[i]}: number of detections"
        if len(f):
            boxes = np.array([d["box"] for d in c["detections"]], np.float32)
            scores = np.array([d["score"] for d in c["detections"]], np.float32)
            np.testing.assert_allclose(f.boxes, boxes, rtol=0, atol=1e-4)
            np.testing.assert_allclose(f.scores, scores, rtol=0, atol=1e-6)
            assert f.labels.tolist() == [d["class_id"] for d in c["detections"]]
            assert f.names == [d["label"] for d in c["detections"]]
    # The shipped frames have people in some cameras and not in others.
    decisions = [f.dispatched for f in ours if f.ok]
    assert any(decisions) and not all(decisions)
    assert sum(len(f) for f in ours) > 0
