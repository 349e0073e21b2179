//! torchvision's `SSD.postprocess_detections` and `GeneralizedRCNNTransform.postprocess` on the
//! host, in float32 like torchvision: decode with `BoxCoder(10, 10, 5, 5)`, clip to the 300x300
//! input, softmax over classes, per class score > threshold and top-k, class-aware NMS, keep
//! the best `max_detections`, map boxes back to the image's own pixels.

/// One detected object.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// x1, y1, x2, y2 in the input image's pixels.
    pub bbox: [f32; 4],
    pub score: f32,
    /// Index into the model's classes (0 is background and never reported).
    pub class_id: usize,
    pub label: String,
}

/// Post-processing settings (torchvision's defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostprocessOptions {
    pub score_threshold: f32,
    pub nms_iou: f32,
    pub topk_candidates: usize,
    pub max_detections: usize,
}

impl Default for PostprocessOptions {
    fn default() -> Self {
        PostprocessOptions { score_threshold: 0.01, nms_iou: 0.45, topk_candidates: 400, max_detections: 200 }
    }
}

const BBOX_XFORM_CLIP: f32 = 4.135_166_6; // ln(1000 / 16)

/// `BoxCoder.decode_single` with weights (10, 10, 5, 5), then clip to `size`.
pub fn decode(rel: &[f32], anchor: &[f32; 4], size: f32) -> [f32; 4] {
    let w = anchor[2] - anchor[0];
    let h = anchor[3] - anchor[1];
    let cx = anchor[0] + 0.5 * w;
    let cy = anchor[1] + 0.5 * h;
    let dx = rel[0] / 10.0;
    let dy = rel[1] / 10.0;
    let dw = (rel[2] / 5.0).min(BBOX_XFORM_CLIP);
    let dh = (rel[3] / 5.0).min(BBOX_XFORM_CLIP);
    let pcx = dx * w + cx;
    let pcy = dy * h + cy;
    let pw = dw.exp() * w;
    let ph = dh.exp() * h;
    let (hw, hh) = (0.5 * pw, 0.5 * ph);
    [(pcx - hw).clamp(0.0, size), (pcy - hh).clamp(0.0, size), (pcx + hw).clamp(0.0, size), (pcy + hh).clamp(0.0, size)]
}

fn area(b: &[f32; 4]) -> f32 {
    (b[2] - b[0]) * (b[3] - b[1])
}

/// IoU as torchvision's NMS kernel computes it.
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    inter / (area(a) + area(b) - inter)
}

/// Greedy NMS (torchvision's `nms` kernel): `order` lists box indices by descending score;
/// returns the kept positions in `order`.
fn nms(boxes: &[[f32; 4]], order: &[usize], thr: f32) -> Vec<usize> {
    let mut suppressed = vec![false; order.len()];
    let mut keep = Vec::new();
    for i in 0..order.len() {
        if suppressed[i] {
            continue;
        }
        keep.push(i);
        for j in i + 1..order.len() {
            if !suppressed[j] && iou(&boxes[order[i]], &boxes[order[j]]) > thr {
                suppressed[j] = true;
            }
        }
    }
    keep
}

/// Scratch space reused across frames so post-processing does not allocate per anchor.
#[derive(Default)]
pub struct Scratch {
    boxes: Vec<[f32; 4]>,
    probs: Vec<f32>,
    cand: Vec<(f32, usize, usize)>,
    shifted: Vec<[f32; 4]>,
}

/// Detections of one frame from its raw head outputs (`loc` `[A*4]`, `conf` `[A*C]`).
#[allow(clippy::too_many_arguments)]
pub fn detections(
    loc: &[f32],
    conf: &[f32],
    anchors: &[[f32; 4]],
    classes: &[String],
    image_size: (u32, u32),
    opts: &PostprocessOptions,
    scratch: &mut Scratch,
) -> Vec<Detection> {
    let c = classes.len();
    let size = crate::arch::INPUT_SIZE as f32;
    let n = anchors.len();
    scratch.boxes.clear();
    scratch.boxes.extend((0..n).map(|a| decode(&loc[4 * a..4 * a + 4], &anchors[a], size)));
    softmax_rows(&conf[..n * c], c, &mut scratch.probs);
    candidates(&scratch.probs, c, opts, &mut scratch.cand);
    let mut kept = batched_nms(&scratch.cand, &scratch.boxes, opts.nms_iou, &mut scratch.shifted);
    kept.truncate(opts.max_detections);
    // resize_boxes: ratios original / resized, in float32.
    let rw = image_size.0 as f32 / size;
    let rh = image_size.1 as f32 / size;
    kept.iter()
        .map(|&i| {
            let (score, a, label) = scratch.cand[i];
            let b = scratch.boxes[a];
            Detection {
                bbox: [b[0] * rw, b[1] * rh, b[2] * rw, b[3] * rh],
                score,
                class_id: label,
                label: classes[label].clone(),
            }
        })
        .collect()
}

/// Softmax of each row of `c` logits in `conf`, into `probs` (same layout).
fn softmax_rows(conf: &[f32], c: usize, probs: &mut Vec<f32>) {
    probs.clear();
    probs.resize(conf.len(), 0.0);
    for (row, out) in conf.chunks_exact(c).zip(probs.chunks_exact_mut(c)) {
        let m = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        let mut sum = 0.0f32;
        for (o, &v) in out.iter_mut().zip(row) {
            *o = (v - m).exp();
            sum += *o;
        }
        for o in out.iter_mut() {
            *o /= sum;
        }
    }
}

/// Per class (background excluded): candidates above the threshold, top-k by score, as
/// (score, anchor, class) in torchvision's concatenation order (class by class, each by
/// descending score).
fn candidates(probs: &[f32], c: usize, opts: &PostprocessOptions, cand: &mut Vec<(f32, usize, usize)>) {
    let n = probs.len() / c;
    cand.clear();
    for label in 1..c {
        let first = cand.len();
        cand.extend((0..n).filter_map(|a| {
            let s = probs[a * c + label];
            (s > opts.score_threshold).then_some((s, a, label))
        }));
        let class = &mut cand[first..];
        class.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
        cand.truncate(first + opts.topk_candidates.min(cand.len() - first));
    }
}

/// torchvision's batched_nms over `cand`: the indices into `cand` it keeps, by descending
/// score. It never suppresses across classes. Like torchvision on the CPU, small sets
/// (<= 4000 coordinates) use the coordinate trick (boxes shifted apart by class, one NMS; the
/// shift changes IoU rounding, so it is reproduced), larger ones one NMS per class.
fn batched_nms(cand: &[(f32, usize, usize)], boxes: &[[f32; 4]], iou: f32, shifted: &mut Vec<[f32; 4]>) -> Vec<usize> {
    let mut kept: Vec<usize> = Vec::new();
    if cand.len() * 4 <= 4000 {
        let max_coord = cand.iter().flat_map(|x| boxes[x.1]).fold(f32::NEG_INFINITY, f32::max);
        shifted.clear();
        shifted.extend(cand.iter().map(|x| {
            let off = x.2 as f32 * (max_coord + 1.0);
            let b = boxes[x.1];
            [b[0] + off, b[1] + off, b[2] + off, b[3] + off]
        }));
        let mut order: Vec<usize> = (0..cand.len()).collect();
        order.sort_by(|&i, &j| cand[j].0.total_cmp(&cand[i].0)); // stable: ties keep order
        kept.extend(nms(shifted, &order, iou).into_iter().map(|p| order[p]));
    } else {
        let mut first = 0;
        while first < cand.len() {
            let label = cand[first].2;
            let end = first + cand[first..].iter().take_while(|x| x.2 == label).count();
            let order: Vec<usize> = cand[first..end].iter().map(|x| x.1).collect();
            kept.extend(nms(boxes, &order, iou).into_iter().map(|p| first + p));
            first = end;
        }
        kept.sort_by(|&i, &j| cand[j].0.total_cmp(&cand[i].0));
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_regression_decodes_to_the_anchor() {
        let a = [10.0, 20.0, 50.0, 100.0];
        let b = decode(&[0.0; 4], &a, 300.0);
        for i in 0..4 {
            assert!((a[i] - b[i]).abs() < 1e-4);
        }
    }

    #[test]
    fn nms_keeps_the_best_of_overlapping_boxes() {
        let boxes = [[0.0, 0.0, 10.0, 10.0], [1.0, 1.0, 10.0, 10.0], [20.0, 20.0, 30.0, 30.0]];
        assert_eq!(nms(&boxes, &[1, 0, 2], 0.45), vec![0, 2]);
        // IoU exactly at the threshold is kept (suppression needs IoU > threshold).
        assert!((iou(&[0.0, 0.0, 2.0, 1.0], &[1.0, 0.0, 3.0, 1.0]) - 1.0 / 3.0).abs() < 1e-6);
    }

    /// Frames are decoded on several threads, each with its own scratch: a scratch that held
    /// other frames' candidates must give what a fresh one gives.
    #[test]
    fn detections_do_not_depend_on_the_scratch_history() {
        let anchors = crate::anchors::default_boxes(&crate::anchors::GRID);
        let classes = vec!["background".to_string(), "person".to_string()];
        let mut seed = 1u32;
        let mut frame = || -> (Vec<f32>, Vec<f32>) {
            let mut next = || {
                seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
                (seed >> 8) as f32 / (1u32 << 24) as f32 * 6.0 - 3.0
            };
            let loc = (0..anchors.len() * 4).map(|_| 0.3 * next()).collect();
            let conf = (0..anchors.len() * 2).map(|_| next()).collect();
            (loc, conf)
        };
        let frames: Vec<_> = (0..3).map(|_| frame()).collect();
        let opts = PostprocessOptions::default();
        let run = |(loc, conf): &(Vec<f32>, Vec<f32>), s: &mut Scratch| {
            detections(loc, conf, &anchors, &classes, (640, 480), &opts, s)
        };
        let mut used = Scratch::default();
        let in_turn: Vec<_> = frames.iter().map(|f| run(f, &mut used)).collect();
        assert!(in_turn.iter().all(|d| !d.is_empty()), "the frames have detections to compare");
        for (f, d) in frames.iter().zip(&in_turn).rev() {
            assert_eq!(&run(f, &mut Scratch::default()), d);
        }
    }
}
