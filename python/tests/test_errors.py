"""Errors: a broken weights file raises WeightsError, the weights lookup names every place it
tried, wrong arrays raise ValueError naming the argument, and a bad frame costs only its own
result."""

import numpy as np
import pytest

import gated_ssd


def test_broken_weights_file_raises_weights_error(tmp_path):
    bad = tmp_path / "broken.safetensors"
    bad.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all}")
    with pytest.raises(gated_ssd.WeightsError) as e:
        gated_ssd.Detector(bad)
    assert isinstance(e.value, gated_ssd.GatedSsdError)
    assert str(bad) in str(e.value) and "safetensors" in str(e.value)
    assert e.value.file == str(bad)


def test_truncated_weights_file_raises_weights_error(tmp_path, repo):
    bad = tmp_path / "truncated.safetensors"
    bad.write_bytes((repo / "weights/person.safetensors").read_bytes()[:100_000])
    with pytest.raises(gated_ssd.WeightsError, match="truncated.safetensors"):
        gated_ssd.Detector(bad)


def test_missing_weights_name_the_file(tmp_path):
    with pytest.raises(gated_ssd.WeightsError, match="nowhere.safetensors"):
        gated_ssd.Detector(tmp_path / "nowhere.safetensors")


def test_weights_env_is_used_and_checked(tmp_path, monkeypatch, repo):
    monkeypatch.setenv(gated_ssd.WEIGHTS_ENV, str(tmp_path / "gone.safetensors"))
    with pytest.raises(gated_ssd.WeightsError, match="GATED_SSD_WEIGHTS"):
        gated_ssd.find_weights()
    monkeypatch.setenv(gated_ssd.WEIGHTS_ENV, str(repo / "weights/person.safetensors"))
    assert gated_ssd.find_weights() == repo / "weights/person.safetensors"


def test_no_weights_anywhere_names_every_place(tmp_path, monkeypatch):
    monkeypatch.delenv(gated_ssd.WEIGHTS_ENV, raising=False)
    places = [("package data", tmp_path / "a.safetensors"), ("checkout", tmp_path / "b.safetensors")]
    monkeypatch.setattr(gated_ssd, "_candidates", lambda: places)
    with pytest.raises(gated_ssd.WeightsError) as e:
        gated_ssd.find_weights()
    msg = str(e.value)
    assert "GATED_SSD_WEIGHTS" in msg and str(places[0][1]) in msg and str(places[1][1]) in msg


def test_shipped_weights_are_found_without_arguments(monkeypatch):
    monkeypatch.delenv(gated_ssd.WEIGHTS_ENV, raising=False)
    p = gated_ssd.find_weights()
    assert p.name == "person.safetensors" and p.stat().st_size > 1_000_000


GOOD = np.zeros((40, 50, 3), np.uint8)


@pytest.mark.parametrize(
    "frame, words",
    [
        (np.zeros((40, 50), np.uint8), "HxWx3"),
        (np.zeros((40, 50, 4), np.uint8), "HxWx3"),
        (np.zeros((2, 40, 50, 3), np.uint8), "HxWx3"),
        (np.zeros((40, 50, 3), np.float32), "uint8"),
        (np.zeros((40, 50, 3), np.int64), "uint8"),
    ],
)
def test_wrong_shape_or_dtype_raises_value_error_naming_the_argument(det, frame, words):
    with pytest.raises(ValueError, match=r"frames\[1\]") as e:
        det.detect([GOOD, frame])
    assert words in str(e.value)
    with pytest.raises(ValueError, match=r"frames\[0\]"):
        det.raw([frame])


def test_wrong_types_raise_type_error_naming_the_argument(det):
    with pytest.raises(TypeError, match=r"frames\[0\]"):
        det.detect([42])
    with pytest.raises(TypeError, match="frames"):
        det.detect("cam0.jpg")
    with pytest.raises(ValueError, match="frames"):
        det.detect(GOOD)
    with pytest.raises(ValueError, match="force_dispatch"):
        det.raw([GOOD], force_dispatch=[True, False])


def test_bad_frame_costs_only_its_own_result(det, six_cam_frames, tmp_path):
    missing = tmp_path / "missing.jpg"
    out = det.detect([np.zeros((0, 10, 3), np.uint8), missing, str(six_cam_frames[0])])
    assert [f.ok for f in out] == [False, False, True]
    assert isinstance(out[0].error, gated_ssd.ImageError) and out[0].error.index == 0
    assert "image 0" in str(out[0].error)
    assert out[1].error.index == 1 and out[1].error.path == str(missing)
    assert out[0].boxes.shape == (0, 4) and out[0].gate_prob is None and not out[0].dispatched
    alone = det.detect([str(six_cam_frames[0])])[0]
    assert out[2].gate_prob == alone.gate_prob and np.array_equal(out[2].boxes, alone.boxes)


def test_options_out_of_range_raise_value_error(det):
    with pytest.raises(ValueError, match="gate_threshold"):
        det.gate_threshold = 1.5
    with pytest.raises(ValueError, match="gate_mode"):
        det.gate_mode = "sometimes"
    assert 0 < det.gate_threshold < 1 and det.gate_mode == "gated"
