//! `Detector::stream` (two batches in flight on two plan runtimes) gives exactly what
//! `Detector::run` gives batch by batch: gate probabilities, dispatch decisions, detections,
//! per-frame errors, in input order, with the GPU-driven gate, the host gate and ungated.

mod common;

use common::{ctx, Golden};
use gated_ssd::{Detector, DetectorOptions, Frame, GateMode};

/// Batches of uneven sizes over the fixture images: one longer than max batch (two GPU
/// batches), one with an image of no pixels in the middle, one empty, one of only that
/// invalid image.
fn batches() -> Vec<Vec<image::DynamicImage>> {
    let golden = Golden::open("efficientnet_b0");
    let imgs: Vec<_> = golden.images().iter().map(|p| common::load_image(p)).collect();
    let at = |i: usize| imgs[i % imgs.len()].clone();
    let invalid = image::DynamicImage::new_rgb8(0, 0);
    let mut middle: Vec<_> = (0..3).map(at).collect();
    middle.insert(1, invalid.clone());
    vec![
        (0..2).map(at).collect(),
        (2..7).map(at).collect(),
        middle,
        Vec::new(),
        vec![invalid],
        (1..4).map(at).collect(),
    ]
}

fn summary(frames: &[gated_ssd::Result<Frame>]) -> Vec<Result<Frame, String>> {
    frames.iter().map(|f| f.as_ref().cloned().map_err(|e| e.to_string())).collect()
}

#[test]
fn stream_matches_batch_by_batch() {
    let opts = DetectorOptions { max_batch: 4, ..Default::default() };
    let mut det = Detector::from_bytes(ctx(), common::synth_weights("efficientnet_b0"), "synth", opts).expect("loads");
    let batches = batches();
    // 0.45 splits the fixture images (gate probabilities 0.35 .. 0.46).
    for (mode, gpu_gate) in [(GateMode::Ungated, false), (GateMode::Gated, true), (GateMode::Gated, false)] {
        det.set_gate_mode(mode);
        det.set_gpu_gate(gpu_gate);
        det.set_gate_threshold(0.45).unwrap();
        let expected: Vec<_> =
            batches.iter().map(|b| summary(&det.run(b, false).expect("batch runs").frames)).collect();
        let mut got = Vec::new();
        det.stream(&batches, |i, report| got.push((i, summary(&report.frames), report.timing))).expect("stream runs");
        let order: Vec<usize> = got.iter().map(|(i, _, _)| *i).collect();
        assert_eq!(order, (0..batches.len()).collect::<Vec<_>>(), "{mode:?} gpu gate {gpu_gate}: batch order");
        for ((i, frames, timing), want) in got.iter().zip(&expected) {
            assert_eq!(frames, want, "{mode:?} gpu gate {gpu_gate}: batch {i}");
            assert_eq!(timing.frames, batches[*i].len());
        }
        let all: Vec<&Result<Frame, String>> = expected.iter().flatten().collect();
        let dispatched = all.iter().filter(|f| f.as_ref().is_ok_and(|f| f.dispatched)).count();
        let valid = all.iter().filter(|f| f.is_ok()).count();
        assert_eq!(all.len() - valid, 2, "the two invalid images are errors");
        assert!(dispatched > 0, "{mode:?}: some frames dispatched");
        if mode == GateMode::Gated {
            assert!(dispatched < valid, "the threshold splits the frames");
        }
        assert!(
            all.iter().any(|f| f.as_ref().is_ok_and(|f| !f.detections.is_empty())),
            "{mode:?}: some detections to compare"
        );
    }
}
