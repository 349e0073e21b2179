//! The early gate (cascade): a file with `gate_early.*` gets a gate on the features.5 tap; in
//! the gated mode the frames it rejects skip features.6..8, the gate, extras and heads, and the
//! frames both gates pass come out bit-identical to the ungated run, on the host path and the
//! GPU-driven one (two compactions). The early gate's probability is checked against an f64
//! reference on the features.5 map the engine computed.

mod common;

use std::sync::{Mutex, OnceLock};

use common::{ctx, f32_tensor, synth_tensor, Golden};
use gated_ssd::{BatchReport, Detector, DetectorOptions, GateMode, RunOptions};

const WIDTH: usize = 16;
const SCALE: f32 = 1.0;
const TAP: &str = "backbone.features.5.2.block.2"; // lite0: the last block's projection
const TAP_HW: usize = 19 * 19;
const TAP_C: usize = 112;

/// The synth-v1 Lite0 weights plus a synthetic early gate (`gate_early.*`, `WIDTH` wide).
fn weights_with_early_gate() -> Vec<u8> {
    let (mut tensors, m) = common::synth_tensors("efficientnet_lite0");
    for (name, shape) in [
        ("gate_early.conv.weight", vec![WIDTH, TAP_C, 1, 1]),
        ("gate_early.conv.bias", vec![WIDTH]),
        ("gate_early.fc.weight", vec![2, WIDTH]),
        ("gate_early.fc.bias", vec![2]),
    ] {
        // Larger than synth-v1's scale so the early probabilities spread over the frames.
        let v: Vec<f32> = synth_tensor(name, &shape, 11).iter().map(|x| SCALE * x).collect();
        tensors.push(f32_tensor(name, &shape, &v));
    }
    let classes = m.json["classes"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect::<Vec<_>>();
    common::serialize(&tensors, &[("arch", "efficientnet_lite0"), ("classes", &classes.join(","))])
}

fn detector(early_gate: bool) -> &'static Mutex<Detector> {
    static ON: OnceLock<Mutex<Detector>> = OnceLock::new();
    static OFF: OnceLock<Mutex<Detector>> = OnceLock::new();
    (if early_gate { &ON } else { &OFF }).get_or_init(|| {
        let opts = DetectorOptions { max_batch: 4, early_gate, keep_intermediates: true, ..Default::default() };
        let det = Detector::from_bytes(ctx(), weights_with_early_gate(), "synth+early", opts).expect("loads");
        assert_eq!(det.has_early_gate(), early_gate);
        Mutex::new(det)
    })
}

struct Setting {
    mode: GateMode,
    gpu: bool,
    early_thr: f32,
    thr: f32,
}

fn run(images: &[image::DynamicImage], s: &Setting, also: Option<&[bool]>) -> BatchReport {
    let mut det = detector(true).lock().unwrap_or_else(|e| e.into_inner());
    run_on(&mut det, images, s, also)
}

/// [`run`] on a detector the caller holds (to read its intermediates before another test's run).
fn run_on(det: &mut Detector, images: &[image::DynamicImage], s: &Setting, also: Option<&[bool]>) -> BatchReport {
    det.set_gate_mode(s.mode);
    det.set_gpu_gate(s.gpu);
    det.set_gate_threshold(s.thr).unwrap();
    det.set_early_gate_threshold(s.early_thr).unwrap();
    let ro = RunOptions { keep_raw: true, also_dispatch: also, ..Default::default() };
    det.run_with(images, &ro).unwrap_or_else(|e| panic!("{:?} (gpu {}): {e}", s.mode, s.gpu))
}

fn images() -> Vec<image::DynamicImage> {
    let golden = Golden::open("efficientnet_lite0");
    let mut images: Vec<_> = golden.images().iter().map(|p| common::load_image(p)).collect();
    images.extend(images.clone()); // longer than max_batch: several batches
    images
}

/// A threshold strictly between the two middle distinct values of `v`.
fn split(v: &[f32]) -> f32 {
    let mut s = v.to_vec();
    s.sort_by(f32::total_cmp);
    s.dedup();
    assert!(s.len() >= 2, "need distinct probabilities, got {s:?}");
    let mid = s.len() / 2;
    0.5 * (s[mid - 1] + s[mid])
}

#[test]
fn early_gate_matches_f64_reference() {
    let images = images();
    let n = images.len().min(4);
    // One lock over the run and the read: the other tests run batches on the same detector.
    let mut det = detector(true).lock().unwrap_or_else(|e| e.into_inner());
    let s = Setting { mode: GateMode::Ungated, gpu: false, early_thr: 0.5, thr: 0.5 };
    let r = run_on(&mut det, &images[..n], &s, None);
    let tap = det.debug_tensor(TAP, n).expect("features.5 map");
    let seed = |name: &str, shape: &[usize]| -> Vec<f64> {
        synth_tensor(name, shape, 11).iter().map(|x| (SCALE * *x) as f64).collect()
    };
    let (cw, cb) = (seed("gate_early.conv.weight", &[WIDTH, TAP_C, 1, 1]), seed("gate_early.conv.bias", &[WIDTH]));
    let (fw, fb) = (seed("gate_early.fc.weight", &[2, WIDTH]), seed("gate_early.fc.bias", &[2]));
    for (i, f) in r.frames.iter().enumerate() {
        let x = &tap[i * TAP_HW * TAP_C..(i + 1) * TAP_HW * TAP_C];
        let mut pooled = [0f64; WIDTH];
        for px in x.chunks_exact(TAP_C) {
            for (o, p) in pooled.iter_mut().enumerate() {
                let z = cb[o] + px.iter().enumerate().map(|(c, v)| cw[o * TAP_C + c] * *v as f64).sum::<f64>();
                *p += z / (1.0 + (-z).exp()) / TAP_HW as f64;
            }
        }
        let l: Vec<f64> =
            (0..2).map(|j| fb[j] + (0..WIDTH).map(|o| fw[j * WIDTH + o] * pooled[o]).sum::<f64>()).collect();
        let want = 1.0 / (1.0 + (l[0] - l[1]).exp());
        let got = f.as_ref().unwrap().early_gate_prob.expect("early gate reported") as f64;
        eprintln!("frame {i}: early p {got:.6} (f64 {want:.6})");
        // f32 arithmetic over 112-term sums of a 361-pixel mean: 1e-4 in probability.
        assert!((got - want).abs() < 1e-4, "frame {i}: early p {got} vs f64 {want}");
    }
}

#[test]
fn cascade_dispatches_frames_both_gates_pass_bit_identical() {
    let images = images();
    let ungated = run(&images, &Setting { mode: GateMode::Ungated, gpu: false, early_thr: 0.5, thr: 0.5 }, None);
    let frame = |r: &BatchReport, i: usize| r.frames[i].as_ref().expect("valid image").clone();
    let pe: Vec<f32> = (0..images.len()).map(|i| frame(&ungated, i).early_gate_prob.unwrap()).collect();
    let pl: Vec<f32> = (0..images.len()).map(|i| frame(&ungated, i).gate_prob.unwrap()).collect();
    let early_thr = split(&pe);
    let passed: Vec<f32> = (0..images.len()).filter(|&i| pe[i] > early_thr).map(|i| pl[i]).collect();
    let thr = split(&passed);
    let expect: Vec<usize> = (0..images.len()).filter(|&i| pe[i] > early_thr && pl[i] > thr).collect();
    let stopped_early = (0..images.len()).filter(|&i| pe[i] <= early_thr).count();
    assert!(!expect.is_empty() && stopped_early > 0 && expect.len() + stopped_early < images.len());
    // One frame the early gate stops, forced through (a camera policy's hold).
    let forced = (0..images.len()).find(|&i| pe[i] <= early_thr).unwrap();
    let also: Vec<bool> = (0..images.len()).map(|i| i == forced).collect();
    for gpu in [false, true] {
        let s = Setting { mode: GateMode::Gated, gpu, early_thr, thr };
        for also in [None, Some(&also[..])] {
            let mut want = expect.clone();
            if also.is_some() {
                want.push(forced);
                want.sort();
            }
            let r = run(&images, &s, also);
            let got: Vec<usize> = r.raw.iter().map(|x| x.frame).collect();
            assert_eq!(got, want, "gpu {gpu}, forced {}: dispatched (pe {pe:?}, pl {pl:?})", also.is_some());
            for x in &r.raw {
                let u = &ungated.raw[x.frame];
                assert!(x.loc == u.loc && x.conf == u.conf, "gpu {gpu}, frame {}: heads differ", x.frame);
            }
            for i in 0..images.len() {
                let (f, u) = (frame(&r, i), frame(&ungated, i));
                assert_eq!(f.early_gate_prob, u.early_gate_prob, "gpu {gpu}, frame {i}: early p");
                let went_on = pe[i] > early_thr || (also.is_some() && i == forced);
                assert_eq!(f.gate_prob, went_on.then(|| pl[i]), "gpu {gpu}, frame {i}: gate p");
                assert_eq!(f.dispatched, want.contains(&i));
                assert_eq!(f.detections, if f.dispatched { u.detections } else { vec![] }, "frame {i}");
            }
        }
        // Nothing passes the early gate: nothing runs after it.
        let none = run(&images, &Setting { mode: GateMode::Gated, gpu, early_thr: 1.0, thr }, None);
        assert!(none.raw.is_empty() && none.frames.iter().all(|f| f.as_ref().unwrap().gate_prob.is_none()));
    }
}

#[test]
fn without_the_early_gate_the_plan_is_the_papers() {
    let images = images();
    let with = run(&images, &Setting { mode: GateMode::Off, gpu: false, early_thr: 0.5, thr: 0.5 }, None);
    assert!(with.frames.iter().all(|f| f.as_ref().unwrap().early_gate_prob.is_none()));
    let mut det = detector(false).lock().unwrap_or_else(|e| e.into_inner());
    det.set_gate_mode(GateMode::Off);
    let without = det.run(&images, true).expect("runs");
    assert_eq!(with.raw, without.raw, "the default SSD with and without the early gate in the plan");
    assert!(!det.plan_stats().dispatches.contains_key("early gate"));
    det.set_gate_mode(GateMode::Ungated);
    let r = det.run(&images, false).expect("runs");
    assert!(r.frames.iter().all(|f| f.as_ref().unwrap().early_gate_prob.is_none()));
}
