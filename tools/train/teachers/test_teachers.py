"""Unit tests of the fusion, the flip and the metrics on cases small enough to work out by hand:
    cd tools/train && python -m pytest teachers/test_teachers.py"""
import numpy as np
import pytest

from .base import Teacher, as_dets
from .ensemble import Ensemble
from .metrics import ap50, at_score
from .wbf import flip_back, fuse


def test_fuse_two_models_by_hand():
    a = np.array([[0, 0, 10, 10, 0.9]], np.float32)  # weight 2
    b = np.array([[1, 1, 11, 11, 0.6],  # IoU 81 / 119 = 0.68 with a's box: fused with it
                  [50, 50, 60, 60, 0.9],  # only b sees it
                  [80, 80, 90, 90, 0.01]], np.float32)  # under `skip`: dropped
    out = fuse([a, b], [2.0, 1.0], iou_thr=0.55, skip=0.02)
    assert out.shape == (2, 5)
    # box: (2*0.9 * a + 1*0.6 * b) / 2.4; score: (2*0.9 + 1*0.6) / (2 + 1)
    np.testing.assert_allclose(out[0], [0.25, 0.25, 10.25, 10.25, 0.8], atol=1e-6)
    np.testing.assert_allclose(out[1], [50, 50, 60, 60, 0.3], atol=1e-6)  # 1*0.9 / 3


def test_fuse_keeps_apart_what_overlaps_too_little():
    a = np.array([[0, 0, 10, 10, 0.8]], np.float32)
    b = np.array([[5, 0, 15, 10, 0.8]], np.float32)  # IoU 1/3
    out = fuse([a, b], [1.0, 1.0])
    assert len(out) == 2 and np.allclose(out[:, 4], 0.4)


def test_fuse_agreeing_models_keep_the_score():
    d = np.array([[2, 3, 20, 30, 0.7]], np.float32)
    out = fuse([d, d, d], [0.5, 1.0, 2.0])
    np.testing.assert_allclose(out, d, atol=1e-6)
    assert fuse([np.zeros((0, 5)), np.zeros((0, 5))], [1, 1]).shape == (0, 5)
    with pytest.raises(ValueError):
        fuse([d], [1.0, 1.0])


def test_flip_back():
    np.testing.assert_allclose(flip_back([[10, 1, 30, 5, 0.5]], 100), [[70, 1, 90, 5, 0.5]])


class BrightColumns(Teacher):
    """Finds the bright block of a test image: its box from the image itself, so a wrong flip
    of the image or of the boxes moves it."""
    name = "bright"

    def detect(self, image):
        cols = np.where(image[:, :, 0].max(0) > 128)[0]
        rows = np.where(image[:, :, 0].max(1) > 128)[0]
        return as_dets([[cols[0], rows[0], cols[-1] + 1, rows[-1] + 1, 0.6]])


def test_ensemble_flip_tta_maps_boxes_back():
    img = np.zeros((20, 100, 3), np.uint8)
    img[4:16, 10:30] = 255
    out = Ensemble([BrightColumns(), BrightColumns()], [1.0, 3.0], tta=True).detect(img)
    np.testing.assert_allclose(out, [[10, 4, 30, 16, 0.6]], atol=1e-5)


def test_metrics_by_hand():
    gts = [[[0, 0, 10, 10]], [[0, 0, 10, 10], [20, 20, 30, 30]]]
    perfect = [np.array([[0, 0, 10, 10, 0.9]]), np.array([[0, 0, 10, 10, 0.8], [20, 20, 30, 30, 0.7]])]
    assert ap50(perfect, gts) == pytest.approx(1.0)
    # a false positive (0.95) above the one true positive (0.5) of one labelled box: AP 0.5
    one = [np.array([[50, 50, 60, 60, 0.95], [0, 0, 10, 10, 0.5]])]
    assert ap50(one, gts[:1]) == pytest.approx(0.5)
    # a duplicate of a matched box is a false positive
    dup = [np.array([[0, 0, 10, 10, 0.9], [0, 0, 10, 10, 0.8]])]
    assert ap50(dup, gts[:1]) == pytest.approx(1.0)
    rec, mean_tp, tp, n = at_score(perfect, gts, 0.75)
    assert (tp, n) == (2, 3) and rec == pytest.approx(2 / 3) and mean_tp == pytest.approx(0.85)
