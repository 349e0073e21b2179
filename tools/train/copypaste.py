"""Copy-paste composites for person detection (round 2 data).

Person crops (a box plus a margin of its own surroundings) are cut from TRAINING images and
pasted onto person-free TRAINING backgrounds, with a feathered alpha so that the pasted
rectangle has no hard edge: alpha is 1 on the person box and ramps to 0 across the margin.
Boxes are carried over exactly (the person box, plus any other person box of the source that
lies mostly inside the pasted region, clipped to it). Distractor patches (random crops of
person-free images, same feathering, no label) are pasted too, and some composites hold only
distractors, so that "a pasted patch" is not a cue for "person".

Sizes follow what the engine sees: every image is resized to 300x300 ignoring its aspect, so a
crop from a WxH source is scaled by (s*300/W, s*300/H) for a random zoom s; the person keeps the
aspect distortion it would have at test time in its own image.

All composites are made directly on a 300x300 canvas (uint8 [3,300,300], boxes xyxy in canvas
pixels).
"""
import math
import random

import torch
import torch.nn.functional as F
from torchvision.transforms import v2

S = 300


def _resize(img, h, w):
    return F.interpolate(img[None].float(), size=(max(1, h), max(1, w)), mode="bilinear",
                         align_corners=False, antialias=True)[0]


def _feather(h, w, core):
    """alpha [h,w]: 1 on core (x1,y1,x2,y2 in patch pixels), ramping linearly to 0 at the patch edge."""
    x1, y1, x2, y2 = core
    ys = torch.arange(h, dtype=torch.float32)[:, None] + 0.5
    xs = torch.arange(w, dtype=torch.float32)[None, :] + 0.5

    def ramp(v, lo, hi, n):
        a = torch.ones_like(v)
        if lo > 0.5:
            a = torch.minimum(a, (v / lo).clamp(0, 1))
        if hi < n - 0.5:
            a = torch.minimum(a, ((n - v) / (n - hi)).clamp(0, 1))
        return a
    return ramp(ys, y1, y2, h) * ramp(xs, x1, x2, w)


# person images are drawn by group, so that the 300 near-identical vtest frames do not swamp
# the COCO photos
PERSON_GROUP_P = dict(photo=0.6, vtest=0.4)


def person_group(source):
    return "vtest" if source == "vtest" else "photo"


class CopyPaste:
    def __init__(self, person_items, bg_items, groups=None, group_p=None, seed=0):
        """person_items / bg_items: lists of (uint8 [3,H,W], boxes [N,4] float) training images.
        groups: a group name per person item (e.g. its source); group_p: probability of drawing
        a crop / image from each group (so that the 300 near-identical vtest frames do not
        swamp the 42 COCO photos)."""
        self.rng = random.Random(seed)
        self.photo = v2.RandomPhotometricDistort(p=0.5)
        self.person_imgs = person_items
        groups = groups or ["all"] * len(person_items)
        self.group_p = group_p or {g: 1.0 for g in set(groups)}
        self.crops = {g: [] for g in self.group_p}  # group -> [(image index, box index)]
        self.images = {g: [] for g in self.group_p}
        for i, ((img, b), g) in enumerate(zip(person_items, groups)):
            h, w = img.shape[-2:]
            self.images[g].append(i)
            for j, bb in enumerate(b.tolist()):
                if bb[3] - bb[1] >= 0.04 * h and bb[3] - bb[1] >= 16 and bb[2] - bb[0] >= 6:
                    self.crops[g].append((i, j))
        self.bgs = bg_items

    def _group(self, pools):
        gs = [g for g in self.group_p if pools[g]]
        return self.rng.choices(gs, weights=[self.group_p[g] for g in gs])[0]

    # ---------------------------------------------------------------------------------
    def background(self):
        img, _ = self.rng.choice(self.bgs)
        h, w = img.shape[-2:]
        sc = self.rng.uniform(0.35, 1.0)
        ar = math.exp(self.rng.uniform(math.log(0.6), math.log(1.6)))
        ch = min(h, int(round(h * sc * math.sqrt(1 / ar))))
        cw = min(w, int(round(w * sc * math.sqrt(ar))))
        y0, x0 = self.rng.randint(0, h - ch), self.rng.randint(0, w - cw)
        out = _resize(img[:, y0:y0 + ch, x0:x0 + cw], S, S)
        if self.rng.random() < 0.5:
            out = out.flip(-1)
        return out

    def _cut(self, img, boxes, j, margin):
        """Region around box j with a relative margin; returns patch, core (in patch px), boxes in patch px."""
        h, w = img.shape[-2:]
        x1, y1, x2, y2 = boxes[j].tolist()
        bw, bh = x2 - x1, y2 - y1
        mx, my = margin * max(bw, 0.4 * bh), margin * bh
        rx1, ry1 = max(0, int(math.floor(x1 - mx))), max(0, int(math.floor(y1 - my)))
        rx2, ry2 = min(w, int(math.ceil(x2 + mx))), min(h, int(math.ceil(y2 + my)))
        patch = img[:, ry1:ry2, rx1:rx2]
        keep = []
        for k, b in enumerate(boxes.tolist()):
            cb = [max(b[0], rx1), max(b[1], ry1), min(b[2], rx2), min(b[3], ry2)]
            if cb[2] <= cb[0] or cb[3] <= cb[1]:
                continue
            vis = (cb[2] - cb[0]) * (cb[3] - cb[1]) / max(1e-6, (b[2] - b[0]) * (b[3] - b[1]))
            if k == j or vis >= 0.6:
                keep.append([cb[0] - rx1, cb[1] - ry1, cb[2] - rx1, cb[3] - ry1])
        core = [x1 - rx1, y1 - ry1, x2 - rx1, y2 - ry1]
        return patch, core, torch.tensor(keep, dtype=torch.float32).reshape(-1, 4)

    def _paste(self, canvas, patch, core, sx, sy, taken, boxes_in_patch=None, max_ioa=0.35):
        """Scale patch by (sx, sy) and put it at a random position (up to 12 tries to avoid
        covering already pasted persons). Returns the pasted boxes in canvas px or None."""
        ph, pw = patch.shape[-2:]
        nh, nw = max(2, int(round(ph * sy))), max(2, int(round(pw * sx)))
        if nh > S or nw > S:
            f = min(S / nh, S / nw)
            nh, nw, sx, sy = max(2, int(nh * f)), max(2, int(nw * f)), sx * f, sy * f
        for _ in range(12):
            # allow the patch to hang over the border a little (persons cut by the frame edge)
            y0 = self.rng.randint(-nh // 5, S - nh + nh // 5)
            x0 = self.rng.randint(-nw // 5, S - nw + nw // 5)
            cx1, cy1, cx2, cy2 = x0 + core[0] * sx, y0 + core[1] * sy, x0 + core[2] * sx, y0 + core[3] * sy
            ok = True
            for t in taken:
                ix = max(0, min(cx2, t[2]) - max(cx1, t[0]))
                iy = max(0, min(cy2, t[3]) - max(cy1, t[1]))
                if ix * iy > max_ioa * (t[2] - t[0]) * (t[3] - t[1]):
                    ok = False
                    break
            if ok:
                break
        else:
            return None
        p = _resize(patch, nh, nw)
        a = _feather(nh, nw, [core[0] * sx, core[1] * sy, core[2] * sx, core[3] * sy])
        # clip to canvas
        py1, px1 = max(0, -y0), max(0, -x0)
        py2, px2 = min(nh, S - y0), min(nw, S - x0)
        if py2 <= py1 or px2 <= px1:
            return None
        reg = canvas[:, y0 + py1:y0 + py2, x0 + px1:x0 + px2]
        aa = a[py1:py2, px1:px2][None]
        canvas[:, y0 + py1:y0 + py2, x0 + px1:x0 + px2] = aa * p[:, py1:py2, px1:px2] + (1 - aa) * reg
        if boxes_in_patch is None:
            return torch.zeros(0, 4)
        b = boxes_in_patch * torch.tensor([sx, sy, sx, sy]) + torch.tensor([x0, y0, x0, y0], dtype=torch.float32)
        full = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
        b = b.clamp(0, S)
        vis = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]) / full.clamp(min=1e-6)
        return b[(vis >= 0.5) & (b[:, 2] - b[:, 0] >= 2) & (b[:, 3] - b[:, 1] >= 4)]

    def _distractor(self, canvas, taken):
        img, _ = self.rng.choice(self.bgs)
        h, w = img.shape[-2:]
        ph = int(h * self.rng.uniform(0.1, 0.6))
        pw = int(ph * math.exp(self.rng.uniform(math.log(0.3), math.log(1.5))))
        pw = min(w, max(8, pw))
        ph = max(8, ph)
        y0, x0 = self.rng.randint(0, h - ph), self.rng.randint(0, w - pw)
        patch = self.photo(img[:, y0:y0 + ph, x0:x0 + pw])
        m = 0.15
        core = [m * pw, m * ph, (1 - m) * pw, (1 - m) * ph]
        s = math.exp(self.rng.uniform(math.log(0.3), math.log(1.3)))
        self._paste(canvas, patch, core, s * S / w, s * S / h, taken, None, max_ioa=0.2)

    # ---------------------------------------------------------------------------------
    def composite(self, n_person=None, n_distract=None):
        canvas = self.background()
        taken = []
        if n_person is None:
            n_person = min(8, 1 + int(self.rng.expovariate(0.6)))
        if n_distract is None:
            n_distract = self.rng.choice([0, 0, 1, 1, 2])
        order = ["d"] * n_distract + ["p"] * n_person
        self.rng.shuffle(order)
        for kind in order:
            if kind == "d":
                self._distractor(canvas, taken)
                continue
            i, j = self.rng.choice(self.crops[self._group(self.crops)])
            img, boxes = self.person_imgs[i]
            h, w = img.shape[-2:]
            patch, core, pb = self._cut(img, boxes, j, self.rng.uniform(0.15, 0.45))
            if self.rng.random() < 0.5:  # flip the patch (and its boxes)
                pw = patch.shape[-1]
                patch = patch.flip(-1)
                core = [pw - core[2], core[1], pw - core[0], core[3]]
                pb = torch.stack([pw - pb[:, 2], pb[:, 1], pw - pb[:, 0], pb[:, 3]], 1) if len(pb) else pb
            patch = self.photo(patch)
            # person height on the canvas, log-uniform 0.08..0.85 of the canvas
            target_h = S * math.exp(self.rng.uniform(math.log(0.08), math.log(0.85)))
            s = target_h / ((core[3] - core[1]) * S / h)
            s *= math.exp(self.rng.uniform(-0.15, 0.15))  # aspect jitter
            sx, sy = s * S / w, s * S / h * math.exp(self.rng.uniform(-0.1, 0.1))
            b = self._paste(canvas, patch, core, sx, sy, taken, pb)
            if b is not None and len(b):
                taken.extend(b.tolist())
        boxes = torch.tensor(taken, dtype=torch.float32).reshape(-1, 4)
        return canvas.round().clamp(0, 255).to(torch.uint8), boxes

    def zoom_paste(self):
        """A whole training person image, shrunk, on a real background (instead of a mean fill)."""
        canvas = self.background()
        i = self.rng.choice(self.images[self._group(self.images)])
        img, boxes = self.person_imgs[i]
        h, w = img.shape[-2:]
        f = self.rng.uniform(0.3, 0.8)
        nh, nw = int(S * f * math.exp(self.rng.uniform(-0.15, 0.15))), int(S * f)
        m = 0.04
        core = [m * w, m * h, (1 - m) * w, (1 - m) * h]
        patch = self.photo(img)
        b = self._paste(canvas, patch, core, nw / w, nh / h, [], boxes)
        b = torch.zeros(0, 4) if b is None else b
        return canvas.round().clamp(0, 255).to(torch.uint8), b

    def mixed(self, r):
        """The training mix, from a uniform draw r in [0, 1): 70 % `composite` (person crops
        pasted), 15 % `zoom_paste` (a whole person image shrunk), 15 % `negative`. Returns
        (kind, image, boxes)."""
        if r < 0.7:
            return ("paste", *self.composite())
        if r < 0.85:
            return ("zoom", *self.zoom_paste())
        return ("negative", *self.negative())

    def negative(self):
        canvas = self.background()
        for _ in range(self.rng.choice([1, 2, 3])):
            self._distractor(canvas, [])
        return canvas.round().clamp(0, 255).to(torch.uint8), torch.zeros(0, 4)
