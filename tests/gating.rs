//! The gate decides: with frames on both sides of the threshold, exactly those above it reach
//! extras and heads (through the compacted index buffer), and their outputs are bit-identical
//! to the ungated run's for the same frames. The paper's default SSD (`GateMode::Off`) gives
//! the same head outputs too.

mod common;

use std::sync::{Mutex, OnceLock};

use common::{ctx, Golden};
use gated_ssd::{BatchReport, Detector, DetectorOptions, GateMode};

/// Run `images` through the binary's one B0 detector (max batch 4) set to `mode`, the GPU-driven
/// gate or not, and threshold `thr`. Gate mode, gate path and threshold are run-time settings
/// (the plan is the same for all), so one detector serves every test here: its pipelines are
/// built once, and each run sees the settings left by others' runs replaced.
fn run(images: &[image::DynamicImage], mode: GateMode, gpu_gate: bool, thr: f32) -> BatchReport {
    static DET: OnceLock<Mutex<Detector>> = OnceLock::new();
    let det = DET.get_or_init(|| {
        let opts = DetectorOptions { max_batch: 4, ..Default::default() };
        let det = Detector::from_bytes(ctx(), common::synth_weights("efficientnet_b0"), "synth", opts).expect("loads");
        // `gpu_gate: None` resolves by adapter: on for GPUs, off for CPU adapters (lavapipe).
        let gpu = ctx().report().device_type != "Cpu";
        assert_eq!(det.gpu_gate(), gpu, "default gate path on {}", ctx().report());
        Mutex::new(det)
    });
    let mut det = det.lock().unwrap_or_else(|e| e.into_inner());
    det.set_gate_mode(mode);
    det.set_gpu_gate(gpu_gate);
    det.set_gate_threshold(thr).expect("a threshold in [0, 1]");
    det.run(images, true).unwrap_or_else(|e| panic!("{mode:?} run (gpu gate {gpu_gate}, threshold {thr}): {e}"))
}

#[test]
fn only_frames_above_threshold_are_dispatched_and_match_ungated() {
    let golden = Golden::open("efficientnet_b0");
    let mut images: Vec<_> = golden.images().iter().map(|p| common::load_image(p)).collect();
    // Repeat so the batch is longer than max_batch (split into batches) and dispatched frames
    // are not a prefix.
    images.extend(images.clone());
    let ungated = run(&images, GateMode::Ungated, false, 0.5);
    let probs: Vec<f32> = ungated.frames.iter().map(|f| f.as_ref().unwrap().gate_prob.unwrap()).collect();
    let mut sorted = probs.clone();
    sorted.sort_by(f32::total_cmp);
    sorted.dedup();
    // A threshold strictly between two distinct probabilities near the middle.
    let mid = sorted.len() / 2;
    let (lo, hi) = (sorted[mid - 1], sorted[mid]);
    assert!(hi > lo, "need distinct gate probabilities, got {sorted:?}");
    let thr = 0.5 * (lo + hi);
    let expected: Vec<usize> = (0..probs.len()).filter(|&i| probs[i] > thr).collect();
    assert!(!expected.is_empty() && expected.len() < probs.len());

    let gated = run(&images, GateMode::Gated, false, thr);
    let dispatched: Vec<usize> = gated.raw.iter().map(|r| r.frame).collect();
    assert_eq!(dispatched, expected, "dispatched frames (threshold {thr}, probs {probs:?})");
    assert_eq!(gated.timing.dispatched, expected.len());
    for (i, f) in gated.frames.iter().enumerate() {
        let f = f.as_ref().unwrap();
        let u = ungated.frames[i].as_ref().unwrap();
        assert_eq!(f.gate_logits, u.gate_logits, "frame {i}: gate logits differ between runs");
        assert_eq!(f.dispatched, expected.contains(&i));
        if f.dispatched {
            assert_eq!(f.detections, u.detections, "frame {i}: detections differ from the ungated run");
        } else {
            assert!(f.detections.is_empty(), "frame {i}: skipped frame has detections");
        }
    }
    for r in &gated.raw {
        let u = &ungated.raw[r.frame];
        assert!(r.loc == u.loc && r.conf == u.conf, "frame {}: head outputs differ from the ungated run", r.frame);
    }

    let off = run(&images, GateMode::Off, false, 0.5);
    assert_eq!(off.raw.len(), images.len());
    for (r, u) in off.raw.iter().zip(&ungated.raw) {
        assert!(r.loc == u.loc && r.conf == u.conf, "frame {}: default SSD differs from ungated", r.frame);
    }
    assert!(off.frames.iter().all(|f| f.as_ref().unwrap().gate_prob.is_none()));

    // Nothing above the threshold: no frame dispatched, nothing computed past the gate.
    let none = run(&images, GateMode::Gated, false, 1.0);
    assert!(none.raw.is_empty() && none.frames.iter().all(|f| !f.as_ref().unwrap().dispatched));
}

/// The GPU-driven gate (compaction + indirect launches in one submission) decides and computes
/// exactly what the host-readback path does.
#[test]
fn gpu_driven_gate_matches_host_readback() {
    let golden = Golden::open("efficientnet_b0");
    let mut images: Vec<_> = golden.images().iter().map(|p| common::load_image(p)).collect();
    images.extend(images.clone());
    // 0.45 splits the fixture images (gate probabilities 0.35 .. 0.46); 1.0 dispatches none,
    // 0.0 all.
    for thr in [0.45f32, 1.0, 0.0] {
        let host = run(&images, GateMode::Gated, false, thr);
        let gpu = run(&images, GateMode::Gated, true, thr);
        let frames = |r: &gated_ssd::BatchReport| r.raw.iter().map(|x| x.frame).collect::<Vec<_>>();
        assert_eq!(frames(&gpu), frames(&host), "threshold {thr}: dispatched frames");
        for (a, b) in gpu.raw.iter().zip(&host.raw) {
            assert!(a.loc == b.loc && a.conf == b.conf, "threshold {thr}, frame {}: outputs differ", a.frame);
        }
        for (a, b) in gpu.frames.iter().zip(&host.frames) {
            assert_eq!(a.as_ref().unwrap(), b.as_ref().unwrap());
        }
    }
}
