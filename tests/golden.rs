//! End to end against torchvision (float64 goldens from `tools/fixtures/make_goldens.py`):
//! synth-v1 weights, real PNG inputs of several sizes and colour types, gate logits, raw
//! `bbox_regression`/`cls_logits` and final detections.
//!
//! Tolerances: gate logits, loc and conf within 5e-4 of the tensor's scale
//! (max |ours - torch| / max |torch|; lavapipe measures 0.5e-5 .. 1.2e-4, PyTorch's own float32
//! run differs from float64 by up to 3.5e-5); detections as sets: same count, and every torchvision
//! detection not tied at the cut-off matched by one of ours with the same label, score within
//! 1e-3 and box corners within 1e-3 of the image size.

mod common;

use common::{assert_close, leased_ctx as ctx, Golden};
use gated_ssd::kernels::KernelProfile;
use gated_ssd::{Detection, Detector, DetectorOptions, GateMode};

const TOL: f64 = 5e-4;

fn detector(config: &str, opts: DetectorOptions) -> Detector {
    Detector::from_bytes(ctx(), common::synth_weights(config), config, opts).expect("synth weights load")
}

fn match_detections(what: &str, ours: &[Detection], boxes: &[f32], scores: &[f32], labels: &[f32], size: (u32, u32)) {
    let n = scores.len();
    assert_eq!(ours.len(), n, "{what}: number of detections");
    let tol_px = 1e-3 * size.0.max(size.1) as f32;
    // Detections whose score ties (within tolerance) with the last kept one may legitimately
    // be swapped with ones just below the cut-off.
    let cutoff = if n > 0 { scores[n - 1] + 1e-3 } else { 0.0 };
    let mut used = vec![false; ours.len()];
    let (mut worst_s, mut worst_b) = (0f32, 0f32);
    for i in 0..n {
        if n == 200 && scores[i] <= cutoff {
            continue;
        }
        let g = &boxes[4 * i..4 * i + 4];
        let hit = ours.iter().enumerate().find(|(j, d)| {
            !used[*j]
                && d.class_id == labels[i] as usize
                && (d.score - scores[i]).abs() <= 1e-3
                && d.bbox.iter().zip(g).all(|(a, b)| (a - b).abs() <= tol_px)
        });
        let (j, d) = hit.unwrap_or_else(|| {
            panic!(
                "{what}: torchvision detection {i} (label {}, score {}, box {g:?}) has no match",
                labels[i], scores[i]
            )
        });
        used[j] = true;
        worst_s = worst_s.max((d.score - scores[i]).abs());
        worst_b = worst_b.max(d.bbox.iter().zip(g).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max));
    }
    eprintln!("{what}: {n} detections matched; worst score diff {worst_s:.2e}, worst box diff {worst_b:.2e} px");
}

fn check_config(config: &str) {
    check_config_with(config, None)
}

fn check_config_with(config: &str, kernels: Option<KernelProfile>) {
    let det = detector(config, DetectorOptions { gate: GateMode::Ungated, kernels, ..Default::default() });
    compare_with_golden(config, &det, &Golden::open(config));
}

/// Run an ungated detector on the golden's images and compare gate logits, raw head outputs
/// and detections with it.
fn compare_with_golden(what: &str, det: &Detector, golden: &Golden) {
    let paths = golden.images();
    let images: Vec<_> = paths.iter().map(|p| common::load_image(p)).collect();
    let report = det.run(&images, true).expect("batch runs");
    let frames: Vec<_> = report.frames.into_iter().map(|f| f.expect("frame ok")).collect();
    let n = images.len();

    let (_, gl) = golden.get("gate_logits");
    let ours: Vec<f32> = frames.iter().flat_map(|f| f.gate_logits.unwrap()).collect();
    assert_close(&format!("{what} gate_logits"), &ours, &gl, TOL);
    if golden.has("early_gate_logits") {
        let (_, el) = golden.get("early_gate_logits");
        let want: Vec<f32> = el.chunks_exact(2).map(|l| 1.0 / (1.0 + (l[0] - l[1]).exp())).collect();
        let ours: Vec<f32> = frames.iter().map(|f| f.early_gate_prob.expect("early gate reported")).collect();
        assert_close(&format!("{what} early gate probability"), &ours, &want, TOL);
    }

    assert_eq!(report.raw.len(), n);
    let (_, loc) = golden.get("loc");
    let (_, conf) = golden.get("conf");
    let lf = loc.len() / n;
    let cf = conf.len() / n;
    for (i, r) in report.raw.iter().enumerate() {
        assert_eq!(r.frame, i);
        assert_close(&format!("{what} frame {i} loc"), &r.loc, &loc[i * lf..(i + 1) * lf], TOL);
        assert_close(&format!("{what} frame {i} conf"), &r.conf, &conf[i * cf..(i + 1) * cf], TOL);
    }
    for (i, f) in frames.iter().enumerate() {
        assert!(f.dispatched);
        let (_, b) = golden.get(&format!("det{i}_boxes"));
        let (_, s) = golden.get(&format!("det{i}_scores"));
        let (_, l) = golden.get(&format!("det{i}_labels"));
        match_detections(&format!("{what} frame {i}"), &f.detections, &b, &s, &l, (f.width, f.height));
    }
}

// One test per model (its intermediate maps, then end to end), each on a context of its own:
// the models compile in parallel, and two tests do not compile one model side by side.

#[test]
fn b0_matches_torchvision() {
    check_intermediates("efficientnet_b0");
    check_config("efficientnet_b0");
}

/// The other kernel family than the adapter's default (tiled on lavapipe), end to end.
#[test]
fn b0_with_the_other_kernel_family_matches_torchvision() {
    let default = KernelProfile::for_adapter(ctx().report());
    let other = if default == KernelProfile::Tiled { KernelProfile::RegisterBlocked } else { KernelProfile::Tiled };
    check_config_with("efficientnet_b0", Some(other));
}

#[test]
fn b0_three_classes_narrow_gate_matches_torchvision() {
    check_config("efficientnet_b0_c3w64");
}

#[test]
fn lite0_matches_torchvision() {
    check_intermediates("efficientnet_lite0");
    check_config("efficientnet_lite0");
}

/// Intermediate maps of the first image, checked before the end-to-end comparison so that a
/// drift is named by its stage. They are stored as float16, hence the looser 2e-3.
fn check_intermediates(config: &str) {
    let golden = Golden::open(config);
    let img = common::load_image(&golden.images()[0]);
    let det = detector(
        config,
        DetectorOptions { gate: GateMode::Ungated, keep_intermediates: true, max_batch: 1, ..Default::default() },
    );
    det.detect(&[img]).expect("runs")[0].as_ref().expect("frame ok");
    let mut compared = 0;
    for (ours, theirs, c) in [
        ("input", "dbg_input", 3),
        ("backbone.features.3.1.block.3", "dbg_tap0", 40),
        ("backbone.features.3.1.block.2", "dbg_tap0", 40),
        ("backbone.features.5.2.block.3", "dbg_tap1", 112),
        ("backbone.features.5.2.block.2", "dbg_tap1", 112),
        ("backbone.features.8", "dbg_tap2", 1280),
        ("backbone.extra.0.2", "dbg_extra0", 512),
        ("backbone.extra.1.2", "dbg_extra1", 256),
        ("backbone.extra.2.2", "dbg_extra2", 256),
    ] {
        // The project conv of the last block is block.3 with squeeze-excitation, block.2 without.
        let Ok(v) = det.debug_tensor(ours, 1) else {
            continue;
        };
        let (_, g) = golden.get(theirs);
        let cp = gated_ssd::kernels::pad4(c) as usize;
        let unpadded: Vec<f32> = v.chunks(cp).flat_map(|p| p[..c as usize].to_vec()).collect();
        assert_close(&format!("{config} {ours}"), &unpadded, &g, 2e-3);
        compared += 1;
    }
    assert_eq!(compared, 7, "{config}: every debug map compared");
}

/// The shipped weights (`weights/person.safetensors`, float16 stored) on real frames against
/// the PyTorch model in float64 (`tools/fixtures/make_shipped_golden.py`): gate logits, raw
/// head outputs and detections, with the same tolerances as the synthetic goldens.
#[test]
fn shipped_weights_match_torchvision() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let weights = std::fs::read(root.join("weights/person.safetensors")).expect("weights/person.safetensors");
    let golden = Golden::open("shipped");
    assert_eq!(
        golden.metadata("weights_fnv1a64"),
        format!("{:016x}", common::fnv1a64(&weights)),
        "tests/fixtures/golden_shipped.safetensors was made from other weights: \
         rerun python tools/fixtures/make_shipped_golden.py"
    );
    let opts = DetectorOptions { gate: GateMode::Ungated, ..Default::default() };
    let det = Detector::from_bytes(ctx(), weights, "person.safetensors", opts).expect("shipped weights load");
    compare_with_golden("shipped", &det, &golden);
    let shown = det.info().score_threshold.unwrap_or(0.5);
    let confident: usize = (0..golden.images().len())
        .map(|i| golden.get(&format!("det{i}_scores")).1.iter().filter(|&&s| s >= shown).count())
        .sum();
    // Real weights on real frames: the comparison covers detections the weights would show
    // (their recommended score), not only low-score noise.
    assert!(confident > 0, "no detection above the recommended score in the shipped golden");
}

/// f16 storage of feature maps (`DetectorOptions::f16_storage`) with the shipped weights on the
/// same real frames, against the same float64 golden. Tolerances (stated for f16 storage, the
/// f32 path keeps the ones above): gate logits, loc and conf within 1e-2 of the tensor's scale
/// (lavapipe measures 2.1e-3 .. 6.4e-3: every map is rounded to an 11-bit mantissa); the
/// gate's decision on every frame identical at the weights' threshold; every detection the
/// weights would show (score >= their score_threshold + 0.02, away from the display cut-off)
/// matched by one of ours with score within 0.01 and box corners within 0.5 % of the image size.
#[test]
fn shipped_weights_f16_storage_match_torchvision() {
    if !ctx().report().f16 {
        eprintln!("adapter has no shader-f16: f16 storage falls back to f32 here, nothing to compare");
        return;
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let weights = std::fs::read(root.join("weights/person.safetensors")).expect("weights/person.safetensors");
    let golden = Golden::open("shipped");
    let opts = DetectorOptions { gate: GateMode::Ungated, f16_storage: Some(true), ..Default::default() };
    let det = Detector::from_bytes(ctx(), weights, "person.safetensors", opts).expect("shipped weights load");
    assert_eq!(det.plan_stats().maps, gated_ssd::kernels::Dtype::F16, "f16 storage was not used");
    let paths = golden.images();
    let images: Vec<_> = paths.iter().map(|p| common::load_image(p)).collect();
    let report = det.run(&images, true).expect("batch runs");
    let frames: Vec<_> = report.frames.into_iter().map(|f| f.expect("frame ok")).collect();
    let n = images.len();
    let tol = 1e-2;
    let (_, gl) = golden.get("gate_logits");
    let ours: Vec<f32> = frames.iter().flat_map(|f| f.gate_logits.unwrap()).collect();
    assert_close("f16 gate_logits", &ours, &gl, tol);
    let threshold = det.gate_threshold();
    for i in 0..n {
        let p = |l: &[f32]| 1.0 / (1.0 + (l[0] - l[1]).exp());
        let (a, b) = (p(&ours[2 * i..2 * i + 2]), p(&gl[2 * i..2 * i + 2]));
        assert_eq!(a > threshold, b > threshold, "frame {i}: gate p {a} (f16 storage) vs {b} (torch) at {threshold}");
    }
    let (_, loc) = golden.get("loc");
    let (_, conf) = golden.get("conf");
    let (lf, cf) = (loc.len() / n, conf.len() / n);
    for (i, r) in report.raw.iter().enumerate() {
        assert_close(&format!("f16 frame {i} loc"), &r.loc, &loc[i * lf..(i + 1) * lf], tol);
        assert_close(&format!("f16 frame {i} conf"), &r.conf, &conf[i * cf..(i + 1) * cf], tol);
    }
    let shown = det.info().score_threshold.unwrap_or(0.5) + 0.02;
    let mut matched = 0;
    for (i, f) in frames.iter().enumerate() {
        let (_, b) = golden.get(&format!("det{i}_boxes"));
        let (_, s) = golden.get(&format!("det{i}_scores"));
        let tol_px = 5e-3 * f.width.max(f.height) as f32;
        let (mut worst_s, mut worst_b) = (0f32, 0f32);
        for (j, &score) in s.iter().enumerate().filter(|(_, &sc)| sc >= shown) {
            let g = &b[4 * j..4 * j + 4];
            let d = f
                .detections
                .iter()
                .find(|d| (d.score - score).abs() <= 0.01 && d.bbox.iter().zip(g).all(|(a, b)| (a - b).abs() <= tol_px))
                .unwrap_or_else(|| panic!("frame {i}: torch detection {j} (score {score}, box {g:?}) unmatched"));
            worst_s = worst_s.max((d.score - score).abs());
            worst_b = worst_b.max(d.bbox.iter().zip(g).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max));
            matched += 1;
        }
        eprintln!("f16 frame {i}: worst score diff {worst_s:.2e}, worst box diff {worst_b:.2e} px");
    }
    assert!(matched > 0, "no shown detection in the shipped golden to compare");
    eprintln!("f16 storage: {matched} shown detections matched");
}
