//! Per-camera memory through the detector: `also_dispatch` adds frames to the gate's on both
//! gate paths (host readback and GPU compaction) with detections equal to the ungated run's, a
//! forced frame with bad pixels fails alone, and `Cameras` makes the decisions its rules
//! (`CameraState`) make when replayed on the ungated outputs, camera by camera.

mod common;

use common::{ctx, Golden};
use std::sync::{Mutex, MutexGuard, OnceLock};

use gated_ssd::{
    CameraPolicy, CameraState, Cameras, Detector, DetectorOptions, Error, Frame, GateMode, Outcome, RawHeads, Reason,
    RunOptions,
};
use image::DynamicImage;

/// One detector for the whole binary (building a plan compiles every pipeline on lavapipe):
/// gate mode, GPU gate and threshold are run-time settings, set for each use.
fn det(mode: GateMode, thr: f32, gpu_gate: bool) -> MutexGuard<'static, Detector> {
    static D: OnceLock<Mutex<Detector>> = OnceLock::new();
    let d = D.get_or_init(|| {
        let opts = DetectorOptions { max_batch: 4, ..Default::default() };
        let d = Detector::from_bytes(ctx(), common::synth_weights("efficientnet_b0"), "synth", opts);
        Mutex::new(d.expect("loads"))
    });
    let mut d = d.lock().unwrap_or_else(|e| e.into_inner());
    d.set_gate_mode(mode);
    d.set_gpu_gate(gpu_gate);
    d.set_gate_threshold(thr).expect("threshold in [0, 1]");
    d
}

/// The fixture images twice (longer than one batch), a threshold between two of their
/// distinct gate probabilities (so the gate splits them), and their ungated frames and raw
/// outputs: computed once for every test.
fn fixture() -> &'static Ungated {
    static U: OnceLock<Ungated> = OnceLock::new();
    U.get_or_init(|| {
        let golden = Golden::open("efficientnet_b0");
        let mut images: Vec<_> = golden.images().iter().map(|p| common::load_image(p)).collect();
        images.extend(images.clone());
        let r = det(GateMode::Ungated, 0.5, false).run(&images, true).expect("ungated");
        let frames: Vec<Frame> = r.frames.into_iter().map(|f| f.unwrap()).collect();
        let mut sorted: Vec<f32> = frames.iter().map(|f| f.gate_prob.unwrap()).collect();
        sorted.sort_by(f32::total_cmp);
        sorted.dedup();
        let mid = sorted.len() / 2;
        Ungated { images, thr: 0.5 * (sorted[mid - 1] + sorted[mid]), frames, raw: r.raw }
    })
}

struct Ungated {
    images: Vec<DynamicImage>,
    thr: f32,
    frames: Vec<Frame>,
    raw: Vec<RawHeads>,
}

#[test]
fn also_dispatch_adds_forced_frames_on_both_gate_paths() {
    let u = fixture();
    let thr = u.thr;
    // A frame with no pixels at position 1, forced: it fails alone. `src(i)`: frame i's
    // index in the ungated run.
    let mut images = u.images.clone();
    images.insert(1, DynamicImage::new_rgb8(0, 0));
    let src = |i: usize| if i > 1 { i - 1 } else { i };
    let n = images.len();
    let probs: Vec<f32> = (0..n).map(|i| if i == 1 { f32::NAN } else { u.frames[src(i)].gate_prob.unwrap() }).collect();
    // Force every third frame, the bad one, and a gate-positive one.
    let first_pos = (0..n).find(|&i| probs[i] > thr).unwrap();
    let flags: Vec<bool> = (0..n).map(|i| i % 3 == 0 || i == 1 || i == first_pos).collect();
    let expected: Vec<usize> = (0..n).filter(|&i| i != 1 && (probs[i] > thr || flags[i])).collect();
    assert!((0..n).any(|i| flags[i] && probs[i] <= thr), "some forced frame is gate-negative");
    assert!(expected.len() < n - 1, "some frame is still skipped");
    for gpu_gate in [false, true] {
        let d = det(GateMode::Gated, thr, gpu_gate);
        let r = d.run_with(&images, &RunOptions { keep_raw: true, also_dispatch: Some(&flags), ..Default::default() });
        let r = r.expect("gated run");
        let what = if gpu_gate { "GPU gate" } else { "host gate" };
        assert!(matches!(r.frames[1], Err(Error::Image { index: 1, .. })), "{what}: {:?}", r.frames[1]);
        let dispatched: Vec<usize> = r.raw.iter().map(|x| x.frame).collect();
        assert_eq!(dispatched, expected, "{what}: threshold {thr}, probs {probs:?}, flags {flags:?}");
        for x in &r.raw {
            let w = &u.raw[src(x.frame)];
            assert!(x.loc == w.loc && x.conf == w.conf, "{what}, frame {}: heads differ from ungated", x.frame);
        }
        for (i, f) in r.frames.iter().enumerate().filter(|(i, _)| *i != 1) {
            let (f, u) = (f.as_ref().unwrap(), &u.frames[src(i)]);
            assert_eq!(f.dispatched, expected.contains(&i), "{what}, frame {i}");
            let want = if f.dispatched { u.detections.clone() } else { Vec::new() };
            assert_eq!(f.detections, want, "{what}, frame {i}: detections");
        }
        // Union with force_dispatch: the listed frames plus the added ones.
        let none = vec![false; n];
        let ro = RunOptions { force_dispatch: Some(&none), also_dispatch: Some(&flags), ..Default::default() };
        let r = d.run_with(&images, &ro).expect("forced run");
        let got: Vec<usize> = (0..n).filter(|&i| r.frames[i].as_ref().is_ok_and(|f| f.dispatched)).collect();
        let want: Vec<usize> = (0..n).filter(|&i| i != 1 && flags[i]).collect();
        assert_eq!(got, want, "{what}: force_dispatch (none) plus also_dispatch");
    }
    let short = vec![true; n - 1];
    let e = det(GateMode::Gated, thr, false)
        .run_with(&images, &RunOptions { also_dispatch: Some(&short), ..Default::default() });
    assert!(matches!(e, Err(Error::InvalidOption { option: "also_dispatch", .. })), "{e:?}");
}

/// Each camera's reasons as `CameraState` gives them, replayed on the ungated outputs of its
/// frames (`frames[c]`: indices into the ungated run).
fn replay(p: &CameraPolicy, thr: f32, frames: &[usize], ungated: &[Frame]) -> Vec<Reason> {
    let mut s = CameraState::default();
    let mut out = Vec::new();
    for &i in frames {
        let u = &ungated[i];
        let forced = s.forced(p);
        let gate_passed = u.gate_prob.unwrap() > thr;
        let dispatched = gate_passed || forced.is_some();
        let best_score = u.detections.iter().map(|d| d.score).reduce(f32::max).filter(|_| dispatched);
        out.push(s.record(p, forced, Outcome { dispatched, gate_passed, gate_prob: u.gate_prob, best_score }));
    }
    out
}

#[test]
fn cameras_follow_their_rules_independently() {
    let Ungated { images, thr, frames: ungated, .. } = fixture();
    let (n, thr) = (images.len() / 2, *thr);
    // The hold starts on about half of the frames: the median of their best scores.
    let mut bests: Vec<f32> =
        ungated.iter().map(|f| f.detections.iter().map(|d| d.score).fold(0.0, f32::max)).collect();
    bests.sort_by(f32::total_cmp);
    let hold_score = bests[bests.len() / 2];
    // Camera 0 sees frames 0, 1, 2, ... every step; camera 1 sees them backwards, every other step.
    let steps = 2 * n;
    let cam0: Vec<usize> = (0..steps).map(|s| s % n).collect();
    let cam1: Vec<usize> = (0..steps).filter(|s| s % 2 == 0).map(|s| n - 1 - (s / 2) % n).collect();
    for gpu_gate in [false, true] {
        let d = det(GateMode::Gated, thr, gpu_gate);
        let policy = CameraPolicy { hold: 2, hold_score, hold_gate: thr.max(0.9), max_skip: Some(2) };
        let mut cams = Cameras::new(&d, 2, policy.clone()).expect("policy is valid");
        let mut got: [Vec<Reason>; 2] = Default::default();
        for s in 0..steps {
            let (tags, imgs): (Vec<usize>, Vec<DynamicImage>) = if s % 2 == 0 {
                (vec![1, 0], vec![images[cam1[s / 2]].clone(), images[cam0[s]].clone()])
            } else {
                (vec![0], vec![images[cam0[s]].clone()])
            };
            for f in cams.step(&tags, &imgs).expect("step").frames {
                let f = f.expect("frame");
                let src = if f.camera == 0 { cam0[f.index as usize] } else { cam1[f.index as usize] };
                let want = if f.frame.dispatched { ungated[src].detections.clone() } else { Vec::new() };
                assert_eq!(f.frame.detections, want, "camera {} frame {}", f.camera, f.index);
                assert_eq!(f.frame.dispatched, f.reason != Reason::Skipped);
                got[f.camera].push(f.reason);
            }
        }
        assert_eq!(got[0], replay(&policy, thr, &cam0, ungated), "camera 0 (gpu_gate {gpu_gate})");
        assert_eq!(got[1], replay(&policy, thr, &cam1, ungated), "camera 1 (gpu_gate {gpu_gate})");
        let all: Vec<Reason> = got.iter().flatten().copied().collect();
        assert!(all.contains(&Reason::Gate) && all.contains(&Reason::Hold), "{got:?}");
        assert_eq!(cams.state(1).unwrap().frames, cam1.len() as u64);
    }
}

#[test]
fn watchdog_dispatches_exactly_every_max_skip_plus_one_frames() {
    let images = &fixture().images[..2];
    // Threshold 1: the gate dispatches nothing; hold 0: only the watchdog forces frames (the
    // synthetic weights' detections saturate at score 1).
    let d = det(GateMode::Gated, 1.0, true);
    let policy = CameraPolicy { hold: 0, hold_score: 1.0, hold_gate: 1.0, max_skip: Some(2) };
    let mut cams = Cameras::new(&d, 1, policy).unwrap();
    for (k, img) in images.iter().cycle().take(9).enumerate() {
        let f = cams.step(&[0], std::slice::from_ref(img)).unwrap().frames.remove(0).unwrap();
        let want = if (k + 1) % 3 == 0 { Reason::Watchdog } else { Reason::Skipped };
        assert_eq!(f.reason, want, "frame {k}");
    }
}

#[test]
fn bad_cameras_and_policies_are_errors() {
    let d = det(GateMode::Gated, 0.5, false);
    let img = vec![DynamicImage::new_rgb8(8, 8); 2];
    let mut cams = Cameras::new(&d, 2, CameraPolicy::default()).unwrap();
    assert!(matches!(cams.step(&[0, 2], &img), Err(Error::UnknownCamera { camera: 2, cameras: 2 })));
    assert!(matches!(cams.step(&[1, 1], &img), Err(Error::DuplicateCamera { camera: 1 })));
    assert!(matches!(cams.step(&[0], &img), Err(Error::InvalidOption { option: "cameras", .. })));
    assert_eq!(cams.state(0).unwrap().frames, 0, "a refused step records nothing");
    assert!(matches!(
        Cameras::new(&d, 0, CameraPolicy::default()),
        Err(Error::InvalidOption { option: "cameras", .. })
    ));
    let low = CameraPolicy { hold_gate: 0.4, ..Default::default() };
    assert!(matches!(Cameras::new(&d, 1, low), Err(Error::InvalidOption { option: "hold_gate", .. })));
}
