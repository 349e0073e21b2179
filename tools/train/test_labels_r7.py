"""Round-7 targets on cases small enough to check by hand:
    cd tools/train && python -m pytest test_labels_r7.py"""
import pytest
import torch

from augment import make_aug
from labels_r7 import is_background, item_boxes, split_view

LABELS = {"a.jpg": [[0, 0, 10, 20, 0.9], [30, 0, 40, 20, 0.2], [50, 0, 60, 20, 0.04]]}


def test_teacher_item_takes_the_ensemble_boxes_above_lo():
    b, s, gt = item_boxes(dict(path="a.jpg", label="teacher", boxes=[[1, 1, 2, 2]]), LABELS, pos=0.25, lo=0.05)
    assert not gt and b.tolist() == [[0, 0, 10, 20], [30, 0, 40, 20]]
    assert s.tolist() == pytest.approx([0.9, 0.2])


def test_manifest_item_keeps_its_own_boxes():
    b, s, gt = item_boxes(dict(path="a.jpg", label="gt", boxes=[[1, 1, 5, 9]]), LABELS)
    assert gt and b.tolist() == [[1, 1, 5, 9]] and s.tolist() == [1.0]


def test_missing_labels_stop():
    with pytest.raises(SystemExit):
        item_boxes(dict(path="b.jpg", label="teacher", boxes=[]), LABELS)


def test_split_view_bands_and_gate_target():
    boxes = torch.tensor([[0., 0, 10, 20], [30, 0, 40, 20]])
    scores = torch.tensor([0.9, 0.2, 0.3])
    # the surviving boxes are items 2 and 1 (item 0 was cropped away)
    pos, ign, gate = split_view(boxes, torch.tensor([2, 1]), scores, False, pos=0.25, gate_full=0.45)
    assert pos.tolist() == [[0, 0, 10, 20]] and ign.tolist() == [[30, 0, 40, 20]]
    assert gate == pytest.approx(0.3 / 0.45)
    _, _, g_full = split_view(boxes[:1], torch.tensor([0]), scores, False, gate_full=0.45)
    assert g_full == 1.0
    pos, ign, g0 = split_view(torch.zeros(0, 4), torch.zeros(0, dtype=torch.int64), scores, False)
    assert len(pos) == len(ign) == 0 and g0 == 0.0
    _, _, g_gt = split_view(boxes[:1], torch.tensor([0]), torch.tensor([1.0]), True)
    assert g_gt == 1.0


def test_background_needs_no_box_from_below():
    assert is_background({}, torch.tensor([0.1]), False, below=0.15)
    assert not is_background({}, torch.tensor([0.1, 0.2]), False, below=0.15)
    assert not is_background({}, torch.tensor([1.0]), True)


def test_augmentation_carries_box_indices():
    """Box 0 is 8 px wide and tall, box 1 8 px high and wide: crops and flips keep each one's
    shape class (a box wider than 9 px of the first kind cannot exist), so an index that followed
    the wrong box shows."""
    torch.manual_seed(0)
    aug = make_aug()
    img = torch.randint(0, 255, (3, 120, 160), dtype=torch.uint8)
    boxes = torch.tensor([[10., 10, 18, 110], [40, 50, 150, 58]])
    seen = set()
    for _ in range(40):
        im, bb, idx = aug(img, boxes, torch.arange(2))
        assert len(bb) == len(idx) and im.dtype == torch.uint8
        for (x1, y1, x2, y2), k in zip(bb.tolist(), idx.tolist()):
            w, h = x2 - x1, y2 - y1
            if max(w, h) > 9:
                assert (h > w) == (k == 0)
                seen.add(k)
    assert seen == {0, 1}
