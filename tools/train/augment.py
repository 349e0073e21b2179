"""SSD-style augmentation (photometric distortion, expand/zoom-out, min-IoU random crop, flip)
with torchvision.transforms.v2, on uint8 images with person boxes."""
import random

import torch
from torchvision import tv_tensors
from torchvision.transforms import v2

MEAN255 = [int(round(255 * m)) for m in (0.485, 0.456, 0.406)]


def make_aug():
    photo = v2.RandomPhotometricDistort(p=0.5)
    zoom = v2.RandomZoomOut(fill={tv_tensors.Image: MEAN255, "others": 0}, side_range=(1.0, 3.0), p=0.5)
    iou = v2.RandomIoUCrop()
    crop_empty = v2.RandomResizedCrop((300, 300), scale=(0.3, 1.0), ratio=(0.5, 2.0), antialias=False)
    flip = v2.RandomHorizontalFlip(0.5)
    sanit = v2.SanitizeBoundingBoxes(min_size=2)

    def aug(img_u8, boxes, labels=None):
        """img_u8 [3,H,W] uint8, boxes [N,4] xyxy pixels -> (img uint8, boxes); with `labels`
        ([N] int64, e.g. box indices), (img, boxes, the surviving boxes' labels)."""
        h, w = img_u8.shape[-2:]
        img = tv_tensors.Image(img_u8)
        bb = tv_tensors.BoundingBoxes(boxes.reshape(-1, 4), format="XYXY", canvas_size=(h, w))
        lab = torch.ones(len(bb), dtype=torch.int64) if labels is None else labels
        img, bb, lab = photo(img, bb, lab)
        img, bb, lab = zoom(img, bb, lab)
        if len(bb):
            out = iou(img, bb, lab)
        elif random.random() < 0.6:
            out = crop_empty(img, bb, lab)
        else:
            out = (img, bb, lab)
        img, bb, lab = flip(*out)
        d = sanit({"image": img, "boxes": bb, "labels": lab})
        out = d["image"].as_subclass(torch.Tensor), d["boxes"].as_subclass(torch.Tensor)
        return out if labels is None else (*out, d["labels"])
    return aug
