//! The six-camera demo (`examples/six_cam`), run headless as a newcomer runs it, on whatever
//! adapter is there (lavapipe in CI): it writes a PNG per camera at the frame's own size, box
//! pixels lie where `summary.json` reports the detections, a frame the gate skipped is left
//! untouched outside its banner, and bad input stops it with a message naming the file.
//!
//! With `weights/person.safetensors` present the shipped frames must also come out right:
//! the pedestrian frames dispatched with boxes, the empty streets skipped. Without it the test
//! uses synth-v1 random weights and a gate threshold that splits the six frames.
//!
//! The example is compiled into this test as a module, so the test needs no separately built
//! binary and exercises exactly the code `cargo run --example six_cam` runs.

mod common;

#[allow(dead_code)]
#[path = "../examples/six_cam/main.rs"]
mod six_cam;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use gated_ssd::{Detector, DetectorOptions, GateMode};
use serde_json::Value;

/// Frames of the shipped default, in camera order.
fn shipped_frames() -> Vec<PathBuf> {
    let dir = Path::new(gated_ssd::locate::CHECKOUT).join("examples/six_cam/frames");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("examples/six_cam/frames")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    v.sort();
    assert_eq!(v.len(), 6, "six shipped frames: {v:?}");
    v
}

/// Which shipped frames show pedestrians (vtest.avi frames); the others are person-free.
const SHIPPED_PERSONS: [bool; 6] = [true, false, true, false, false, true];

fn real_weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/person.safetensors")
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("six_cam-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn args(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// Weights for the demo and the extra arguments they need: the real file as it is, or
/// synth-v1 weights with a gate threshold between the frames' gate probabilities (computed
/// here through the library, ungated) so that both decisions appear, and few detections
/// (random weights find "persons" everywhere).
fn weights_for(frames: &[PathBuf]) -> (PathBuf, Vec<String>, bool) {
    static W: OnceLock<(PathBuf, Vec<String>, bool)> = OnceLock::new();
    W.get_or_init(|| make_weights(frames)).clone()
}

fn make_weights(frames: &[PathBuf]) -> (PathBuf, Vec<String>, bool) {
    let real = real_weights();
    if real.exists() {
        return (real, Vec::new(), true);
    }
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
    eprintln!("{} is missing: testing the demo with synth-v1 random weights", real.display());
    let bytes = common::synth_weights("efficientnet_b0");
    // One file for every run (written whole, then renamed, so parallel runs never see half).
    let path = dir.join("six_cam-synth_b0.safetensors");
    let part = dir.join(format!("six_cam-synth_b0.{}.part", std::process::id()));
    std::fs::write(&part, &bytes).unwrap();
    std::fs::rename(&part, &path).unwrap();
    let imgs: Vec<_> = frames.iter().map(|p| common::load_image(p)).collect();
    let opts = DetectorOptions { gate: GateMode::Ungated, ..Default::default() };
    let det = Detector::from_bytes(common::ctx(), bytes, "synth", opts).expect("synth loads");
    let mut probs: Vec<f32> =
        det.detect(&imgs).expect("probe run").into_iter().map(|f| f.unwrap().gate_prob.unwrap()).collect();
    probs.sort_by(f32::total_cmp);
    let (lo, hi) = (probs[2], probs[3]);
    assert!(hi > lo, "synth gate probabilities must differ: {probs:?}");
    let thr = 0.5 * (lo + hi);
    let extra = args(&["--gate-threshold", &thr.to_string(), "--max-detections", "6"]);
    (path, extra, false)
}

fn rgb(img: &image::RgbImage, x: i64, y: i64) -> [u8; 3] {
    img.get_pixel(x as u32, y as u32).0
}

/// Check one camera's PNG against its source frame and the summary entry.
fn check_camera(out: &Path, cam: &Value, source: &Path, score_threshold: f64) -> usize {
    let c = cam["index"].as_u64().unwrap();
    let png = out.join(cam["png"].as_str().unwrap());
    let drawn = image::open(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display())).to_rgb8();
    let src = image::open(source).unwrap().to_rgb8();
    assert_eq!(drawn.dimensions(), src.dimensions(), "cam{c}.png has the frame's size");
    assert_eq!((cam["width"].as_u64().unwrap() as u32, cam["height"].as_u64().unwrap() as u32), src.dimensions());
    let banner = cam["banner_height"].as_u64().unwrap() as u32;
    assert!(banner > 10 && banner < src.height() / 4, "banner height {banner}");
    // The banner is drawn: its pixels differ from the source.
    let changed = (0..banner)
        .flat_map(|y| (0..src.width()).map(move |x| (x, y)))
        .filter(|&(x, y)| drawn.get_pixel(x, y) != src.get_pixel(x, y))
        .count();
    assert!(changed as f64 > 0.5 * (banner * src.width()) as f64, "cam{c}: banner drawn");
    let dets = cam["detections"].as_array().unwrap();
    if !cam["dispatched"].as_bool().unwrap() {
        assert!(dets.is_empty(), "cam{c} skipped by the gate has no detections");
        // ... and no boxes: below the banner the PNG is the frame itself.
        for y in banner..src.height() {
            for x in 0..src.width() {
                assert_eq!(
                    drawn.get_pixel(x, y),
                    src.get_pixel(x, y),
                    "cam{c} was skipped, yet pixel ({x}, {y}) was drawn on"
                );
            }
        }
        return 0;
    }
    let t = cam["line_width"].as_i64().unwrap();
    assert!(t >= 2);
    let mut checked = 0;
    let mut outlines = (0, 0);
    let mut edges = (0, 0);
    for d in dets {
        let r: Vec<i64> = d["rect"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
        let b: Vec<f64> = d["box"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        for k in 0..4 {
            assert!((r[k] as f64 - b[k]).abs() <= 1.0, "cam{c}: drawn rect {r:?} is the reported box {b:?}");
        }
        let score = d["score"].as_f64().unwrap();
        assert!(score >= score_threshold - 1e-6, "only detections at the display threshold are drawn");
        let color: Vec<u8> = d["color"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as u8).collect();
        // Pixels on the rectangle's four edges (outside the banner) carry the box colour;
        // other boxes' labels may hide some of them.
        let (x0, y0, x1, y1) = (r[0], r[1], r[2], r[3]);
        let mut edge: Vec<(i64, i64)> = Vec::new();
        for x in x0..=x1 {
            edge.push((x, y0));
            edge.push((x, y1));
        }
        for y in y0..=y1 {
            edge.push((x0, y));
            edge.push((x1, y));
        }
        edge.retain(|&(_, y)| y >= banner as i64);
        if edge.is_empty() {
            continue;
        }
        let hits = edge.iter().filter(|&&(x, y)| rgb(&drawn, x, y) == color[..]).count();
        assert!(
            hits * 3 >= edge.len(),
            "cam{c}: box {r:?}: {hits} of {} edge pixels have the box colour {color:?}",
            edge.len()
        );
        edges.0 += edge.len();
        edges.1 += hits;
        // Just outside and just inside the side lines: the dark outline.
        if x1 > x0 + 2 * t {
            let (w, top) = (drawn.width() as i64, (banner as i64).max(y0 + t + 1));
            for y in top..y1 - t {
                for x in [x0 - 1, x0 + t, x1 - t, x1 + 1] {
                    if (0..w).contains(&x) {
                        outlines.0 += 1;
                        outlines.1 += (rgb(&drawn, x, y) == [0, 0, 0]) as usize;
                    }
                }
            }
        }
        checked += 1;
    }
    assert!(edges.1 * 4 >= edges.0 * 3, "cam{c}: {} of {} box edge pixels have the box colour", edges.1, edges.0);
    assert!(
        outlines.1 * 2 >= outlines.0,
        "cam{c}: {} of {} pixels beside the box lines are the dark outline",
        outlines.1,
        outlines.0
    );
    checked
}

#[test]
fn demo_writes_annotated_pngs_matching_its_summary() {
    let dir = scratch("single");
    let frames = shipped_frames();
    let (weights, extra, real) = weights_for(&frames);
    let out = dir.join("out");
    let mut a = args(&["--weights", weights.to_str().unwrap(), "--out", out.to_str().unwrap(), "--runs", "1"]);
    a.extend(extra);
    let wrote = six_cam::run(&a).unwrap_or_else(|f| panic!("demo failed: {}", f.message));
    assert_eq!(wrote, out);

    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let cams = summary["cameras"].as_array().unwrap();
    assert_eq!(cams.len(), 6);
    let thr = summary["gate_threshold"].as_f64().unwrap();
    // Boxes are drawn from the weights' recommended score when they have one, else 0.5.
    let wf = gated_ssd::weights::WeightFile::open(&weights).expect("weights open");
    let recommended = wf.metadata().get("score_threshold").map(|s| s.parse::<f32>().unwrap()).unwrap_or(0.5);
    assert_eq!(summary["score_threshold"].as_f64().unwrap(), recommended as f64);
    let mut boxes = 0;
    for (c, cam) in cams.iter().enumerate() {
        assert_eq!(cam["camera"], six_cam::CAMERAS[c].0);
        // With an early gate a frame goes on only past it; the gate never ran on one it stopped.
        let early = summary["early_gate_threshold"].as_f64().zip(cam["early_gate_prob"].as_f64());
        let passed_early = early.is_none_or(|(t, e)| e > t);
        assert_eq!(cam["gate_prob"].is_null(), !passed_early, "cam{c}: gate ran only past the early gate");
        let p = cam["gate_prob"].as_f64().unwrap_or(0.0);
        let dispatched = cam["dispatched"].as_bool().unwrap();
        assert_eq!(dispatched, passed_early && p > thr, "cam{c}: p {p} vs threshold {thr}, early {early:?}");
        boxes += check_camera(&out, cam, &frames[c], recommended as f64);
    }
    let decisions: Vec<bool> = cams.iter().map(|c| c["dispatched"].as_bool().unwrap()).collect();
    assert!(
        decisions.iter().any(|&d| d) && decisions.iter().any(|&d| !d),
        "the shipped frames show both decisions: {decisions:?}"
    );
    if real {
        // With the trained weights no pedestrian frame is skipped (the safety side) and each
        // gets boxes; the gate saves work on at least one empty frame. An empty frame that is
        // dispatched anyway costs time only (weights/README.md lists which).
        for (c, cam) in cams.iter().enumerate() {
            if SHIPPED_PERSONS[c] {
                assert!(decisions[c], "cam{c} shows pedestrians: dispatched");
                assert!(
                    !cam["detections"].as_array().unwrap().is_empty(),
                    "cam{c} shows pedestrians: at least one box"
                );
            }
        }
        let skipped: Vec<usize> = (0..6).filter(|&c| !SHIPPED_PERSONS[c] && !decisions[c]).collect();
        assert!(!skipped.is_empty(), "the gate skips at least one empty frame: {decisions:?}");
        eprintln!("empty frames skipped: {skipped:?} of [1, 3, 4]");
    }
    eprintln!("checked {boxes} boxes");

    let ov = image::open(out.join("overview.png")).unwrap();
    assert!(ov.width() >= 1200 && ov.height() >= 1000, "overview {}x{}", ov.width(), ov.height());
    let cmp = &summary["comparison"];
    assert_eq!(cmp["runs"], 1);
    let (o, g) = (cmp["default_ssd"]["total_ms"].as_f64().unwrap(), cmp["gated"]["total_ms"].as_f64().unwrap());
    assert!(o > 0.0 && g > 0.0);
    // One run per mode: its fastest and slowest batch are the median.
    for (key, median) in [("default_ssd_range_ms", o), ("gated_range_ms", g)] {
        let r: Vec<f64> = cmp[key].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert_eq!(r, vec![median, median], "{key}");
    }
    assert_eq!(cmp["default_ssd"]["dispatched"], 6);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sequence_writes_one_set_per_step() {
    let dir = scratch("sequence");
    let frames = shipped_frames();
    let seq = dir.join("seq");
    // Two steps: the shipped frames, then the same frames one camera further round.
    for c in 0..6 {
        let d = seq.join(format!("cam{c}"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::copy(&frames[c], d.join("000.jpg")).unwrap();
        std::fs::copy(&frames[(c + 1) % 6], d.join("001.jpg")).unwrap();
    }
    let (weights, extra, _) = weights_for(&frames);
    let out = dir.join("out");
    let mut a = args(&[
        "--sequence",
        seq.to_str().unwrap(),
        "--weights",
        weights.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    a.extend(extra);
    six_cam::run(&a).unwrap_or_else(|f| panic!("demo failed: {}", f.message));
    for step in 0..2 {
        let sd = out.join(format!("step{step:04}"));
        let summary: Value = serde_json::from_str(&std::fs::read_to_string(sd.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["step"], step);
        for (c, cam) in summary["cameras"].as_array().unwrap().iter().enumerate() {
            let src = &frames[(c + step) % 6];
            assert!(cam["source"].as_str().unwrap().ends_with(&format!("00{step}.jpg")));
            check_camera(&sd, cam, src, summary["score_threshold"].as_f64().unwrap());
        }
        assert!(sd.join("overview.png").exists());
    }
    assert!(!out.join("step0002").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

fn fails(a: &[String]) -> six_cam::Failure {
    match six_cam::run(a) {
        Ok(_) => panic!("the demo should have failed for {a:?}"),
        Err(f) => f,
    }
}

#[test]
fn bad_frames_are_named_and_fail() {
    let dir = scratch("errors");
    let frames = shipped_frames();
    let paths: Vec<String> = frames.iter().map(|p| p.display().to_string()).collect();
    let weights = dir.join("any.safetensors");
    std::fs::write(&weights, b"not used: frames are checked first").unwrap();
    let w = args(&["--weights", weights.to_str().unwrap(), "--runs", "0"]);

    // Five frames.
    let mut a = w.clone();
    a.extend(paths[..5].iter().cloned());
    let f = fails(&a);
    assert_eq!(f.code, 1);
    assert!(f.message.contains("expected 6 frames") && f.message.contains("got 5"), "{}", f.message);

    // A missing frame.
    let missing = dir.join("no-such-frame.jpg");
    let mut a = w.clone();
    a.extend(paths[..5].iter().cloned());
    a.push(missing.display().to_string());
    let f = fails(&a);
    assert_eq!(f.code, 1);
    assert!(f.message.contains(&missing.display().to_string()), "{}", f.message);

    // An unreadable frame.
    let broken = dir.join("broken.jpg");
    std::fs::write(&broken, b"this is not a JPEG").unwrap();
    let mut a = w.clone();
    a.push(broken.display().to_string());
    a.extend(paths[1..].iter().cloned());
    let f = fails(&a);
    assert_eq!(f.code, 1);
    assert!(f.message.contains(&broken.display().to_string()), "{}", f.message);

    // A --frames folder with the wrong number of images.
    let few = dir.join("few");
    std::fs::create_dir_all(&few).unwrap();
    std::fs::copy(&frames[0], few.join("a.jpg")).unwrap();
    let mut a = w.clone();
    a.extend(args(&["--frames", few.to_str().unwrap()]));
    let f = fails(&a);
    assert_eq!(f.code, 1);
    assert!(f.message.contains("got 1") && f.message.contains("few"), "{}", f.message);

    // A sequence whose cameras have different frame counts.
    let seq = dir.join("seq");
    for (c, frame) in frames.iter().enumerate().take(6) {
        let d = seq.join(format!("cam{c}"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::copy(frame, d.join("0.jpg")).unwrap();
        if c != 4 {
            std::fs::copy(frame, d.join("1.jpg")).unwrap();
        }
    }
    let mut a = w.clone();
    a.extend(args(&["--sequence", seq.to_str().unwrap()]));
    let f = fails(&a);
    assert_eq!(f.code, 1);
    assert!(f.message.contains("cam4"), "{}", f.message);

    // Missing weights: says where weights come from.
    let f = fails(&args(&["--weights", dir.join("none.safetensors").to_str().unwrap()]));
    assert_eq!(f.code, 2);
    assert!(f.message.contains("none.safetensors") && f.message.contains("tools/train"), "{}", f.message);

    // Usage errors.
    assert_eq!(fails(&args(&["--gate-threshold", "2"])).code, 2);
    assert_eq!(fails(&args(&["--bogus"])).code, 2);
    let _ = std::fs::remove_dir_all(&dir);
}
