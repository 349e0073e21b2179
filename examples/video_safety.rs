//! Safety of the gate over time, with per-camera memory off and on (`gated_ssd::Cameras`):
//! frames with people skipped, the longest run of skipped frames on a camera showing a person,
//! detections >= 0.5 lost against the ungated detector, and the share of empty frames skipped.
//! `tools/video_safety.sh` runs it on the held-out data (one command); docs/CAMERAS.md
//! holds today's figures.
//!
//! ```text
//! cargo run --release --example video_safety -- --manifest M.json --bikes DIR [--weights FILE]
//!     [--bikes-frames N] [--steps N] [--live]
//! ```
//!
//! Streams: the held-out walkway frames (manifest `vtest`, split `held`, one camera), the
//! first 125 frames in `--bikes DIR` (5 s, one camera; "shows a person": the ungated
//! detector finds one at 0.5 or more, there are no labels), and six cameras assembled from the held-out photos (manifest
//! `coco128` and `photos`, split `held`): runs of 4..12 frames of one photo, person and empty
//! runs alternating, a sliding crop so no two frames are equal. Every frame runs once ungated;
//! each policy is then replayed on those outputs with `CameraState` (the rules `Cameras` runs).
//! With weights that have an early gate, every figure is given for the paper's gate and for the
//! cascade (early gate, then the gate). With `--live` the detector's gates and the default
//! policy also run live through `Cameras`, which must decide exactly as the replay
//! (tests/cameras.rs checks the same on synthetic weights).

use std::path::{Path, PathBuf};

use gated_ssd::{CameraPolicy, CameraState, Cameras, Detector, DetectorOptions, GateMode, GpuContext, Outcome, Reason};
use image::{DynamicImage, GenericImageView};

/// The gates a replay applies: the gate's threshold, and the early gate's for the cascade.
#[derive(Clone, Copy)]
struct Gates {
    thr: f32,
    early: Option<f32>,
}

impl Gates {
    fn pass(&self, s: &Seen) -> bool {
        s.prob > self.thr && self.early.is_none_or(|t| s.early.is_some_and(|e| e > t))
    }

    fn name(&self) -> String {
        match self.early {
            Some(t) => format!("cascade (early gate {t}, gate {})", self.thr),
            None => format!("paper's gate ({})", self.thr),
        }
    }
}

/// Score of the detections counted (and the hold's display score).
const COUNTED: f32 = 0.5;
/// Frames per camera of the six-camera sequences (`--steps`).
const SIX_CAM_STEPS: usize = 30;
/// Frames of the bikes clip (its first 5 s at 25 fps; `--bikes-frames`).
const BIKES_FRAMES: usize = 125;

/// A frame of a stream: where its pixels come from, and whether it shows a person (`None`:
/// no label; taken from the ungated detections).
#[derive(Clone)]
struct Item {
    path: PathBuf,
    /// Crop offset (x, y) in pixels: the sliding crop of the six-camera sequences.
    shift: Option<(u32, u32)>,
    person: Option<bool>,
}

struct Stream {
    name: String,
    /// `cams[c]`: camera c's frames in order.
    cams: Vec<Vec<Item>>,
}

/// What the ungated detector made of a frame.
#[derive(Clone)]
struct Seen {
    prob: f32,
    /// The early gate's probability, with weights that have one.
    early: Option<f32>,
    scores: Vec<f32>,
    person: bool,
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned()
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let manifest = arg(&args, "--manifest").ok_or("--manifest FILE is required")?;
    let bikes = arg(&args, "--bikes").ok_or("--bikes DIR is required")?;
    let weights = gated_ssd::locate::weights(arg(&args, "--weights").as_deref().map(Path::new), &[])
        .map_err(|e| e.to_string())?;
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).map_err(|e| format!("{manifest}: {e}"))?)
            .map_err(|e| format!("{manifest}: {e}"))?;
    let count = |name: &str, default: usize| -> Result<usize, String> {
        arg(&args, name).map_or(Ok(default), |v| v.parse().map_err(|e| format!("{name} {v}: {e}")))
    };
    let bikes = bikes_stream(Path::new(&bikes), count("--bikes-frames", BIKES_FRAMES)?)?;
    let streams = [walkway(&m)?, bikes, six_cam(&m, count("--steps", SIX_CAM_STEPS)?)?];
    let ctx = GpuContext::new().map_err(|e| e.to_string())?;
    let opts = DetectorOptions { gate: GateMode::Ungated, ..Default::default() };
    let mut det = Detector::from_path(ctx.clone(), &weights, opts).map_err(|e| e.to_string())?;
    det.set_score_threshold(det.info().score_threshold.unwrap_or(0.2).min(COUNTED)).map_err(|e| e.to_string())?;
    let thr = det.gate_threshold();
    let paper = Gates { thr, early: None };
    let cascade = det.has_early_gate().then(|| Gates { thr, early: Some(det.early_gate_threshold()) });
    println!("adapter: {}", ctx.report());
    println!("weights: {} (gate threshold {thr}); detections counted at score >= {COUNTED}", weights.display());
    let seen: Vec<Vec<Vec<Seen>>> = streams.iter().map(|s| ungated(&det, s)).collect::<Result<_, _>>()?;
    let policies = sweep(thr);
    let rows: Vec<Vec<Metrics>> =
        policies.iter().map(|p| seen.iter().map(|s| metrics(p, paper, s)).collect()).collect();
    print_sweep(&policies, &rows, &streams);
    let chosen = choose(&policies, &rows);
    println!("\nchosen (goal met on every stream with max_skip <= {DEFAULT_MAX_SKIP}; fewest person frames skipped, then most empty frames skipped): {}", words(&policies[chosen]));
    for g in std::iter::once(paper).chain(cascade) {
        println!("\n{}, per stream, memory off | default policy ({})", g.name(), words(&CameraPolicy::default()));
        let default_row: Vec<Metrics> = seen.iter().map(|s| metrics(&CameraPolicy::default(), g, s)).collect();
        let off_row: Vec<Metrics> = seen.iter().map(|s| metrics(&CameraPolicy::off(), g, s)).collect();
        print_pair(&streams, &off_row, &default_row);
    }
    if args.iter().any(|a| a == "--live") {
        det.set_gate_mode(GateMode::Gated);
        let g = cascade.unwrap_or(paper); // what the gated detector runs
        for (label, p) in [("memory off", CameraPolicy::off()), ("default", CameraPolicy::default())] {
            for (s, sn) in streams.iter().zip(&seen) {
                let replayed: Vec<Vec<Reason>> =
                    replay(&p, g, sn).iter().map(|c| c.iter().map(|r| r.0).collect()).collect();
                if live(&det, &p, s)? != replayed {
                    return Err(format!("{label}, {}: live decisions differ from the replay", s.name));
                }
                println!("live Cameras run, {label}, {}: same decisions as the replay", s.name);
            }
        }
    }
    Ok(())
}

fn held<'a>(m: &'a serde_json::Value, source: &'a str) -> impl Iterator<Item = &'a serde_json::Value> + 'a {
    m.as_array().into_iter().flatten().filter(move |r| r["split"] == "held" && r["source"] == source)
}

fn labelled(r: &serde_json::Value) -> Item {
    let person = r["boxes"].as_array().is_some_and(|b| !b.is_empty());
    Item { path: PathBuf::from(r["path"].as_str().unwrap_or_default()), shift: None, person: Some(person) }
}

fn walkway(m: &serde_json::Value) -> Result<Stream, String> {
    let mut v: Vec<Item> = held(m, "vtest").map(labelled).collect();
    v.sort_by(|a, b| a.path.cmp(&b.path));
    if v.is_empty() {
        return Err("the manifest has no held-out vtest frames".into());
    }
    Ok(Stream { name: format!("walkway ({} frames)", v.len()), cams: vec![v] })
}

fn bikes_stream(dir: &Path, frames: usize) -> Result<Stream, String> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("--bikes {}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jpg" || x == "png"))
        .collect();
    v.sort();
    v.truncate(frames);
    let items: Vec<Item> = v.into_iter().map(|path| Item { path, shift: None, person: None }).collect();
    Ok(Stream { name: format!("bikes.mp4 ({} frames)", items.len()), cams: vec![items] })
}

/// Six cameras over the held-out photos: alternating empty and person runs of 4..12 frames.
fn six_cam(m: &serde_json::Value, steps: usize) -> Result<Stream, String> {
    let all: Vec<Item> = held(m, "coco128").chain(held(m, "photos")).map(labelled).collect();
    let (people, empty): (Vec<Item>, Vec<Item>) = all.into_iter().partition(|i| i.person == Some(true));
    if people.is_empty() || empty.is_empty() {
        return Err("the manifest needs held-out photos with and without people".into());
    }
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = |n: usize| {
        rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((rng >> 33) as usize) % n
    };
    let (mut pi, mut ei) = (0usize, 0usize);
    let mut cams = Vec::new();
    for c in 0..6 {
        let mut v = Vec::new();
        let mut person = c % 2 == 1;
        while v.len() < steps {
            let len = 4 + next(9);
            let src = if person { &people[pi % people.len()] } else { &empty[ei % empty.len()] };
            (pi, ei) = if person { (pi + 1, ei) } else { (pi, ei + 1) };
            for k in 0..len.min(steps - v.len()) {
                v.push(Item { shift: Some((2 * k as u32, k as u32)), ..src.clone() });
            }
            person = !person;
        }
        cams.push(v);
    }
    Ok(Stream { name: format!("six cameras ({steps} steps)"), cams })
}

/// The frame's pixels: the file, cropped by 24 pixels less each way and shifted when asked.
fn load(i: &Item) -> Result<DynamicImage, String> {
    let img = gated_ssd::image_file::open(&i.path).map_err(|e| e.to_string())?;
    Ok(match i.shift {
        Some((x, y)) => {
            let (w, h) = img.dimensions();
            img.crop_imm(x.min(w / 8), y.min(h / 8), w - w / 8, h - h / 8)
        }
        None => img,
    })
}

/// Every frame of `s` through the ungated detector, six at a time.
fn ungated(det: &Detector, s: &Stream) -> Result<Vec<Vec<Seen>>, String> {
    let mut out = Vec::new();
    for cam in &s.cams {
        let mut seen = Vec::with_capacity(cam.len());
        for chunk in cam.chunks(6) {
            eprint!(".");
            let imgs: Vec<DynamicImage> = chunk.iter().map(load).collect::<Result<_, _>>()?;
            let frames = det.detect(&imgs).map_err(|e| e.to_string())?;
            for (item, f) in chunk.iter().zip(frames) {
                let f = f.map_err(|e| format!("{}: {e}", item.path.display()))?;
                let scores: Vec<f32> = f.detections.iter().map(|d| d.score).collect();
                let person = item.person.unwrap_or(scores.iter().any(|&x| x >= COUNTED));
                seen.push(Seen { prob: f.gate_prob.unwrap_or(1.0), early: f.early_gate_prob, scores, person });
            }
        }
        out.push(seen);
    }
    Ok(out)
}

/// `p` replayed on the ungated outputs: per camera, per frame (reason, dispatched).
fn replay(p: &CameraPolicy, g: Gates, cams: &[Vec<Seen>]) -> Vec<Vec<(Reason, bool)>> {
    cams.iter()
        .map(|cam| {
            let mut st = CameraState::default();
            cam.iter()
                .map(|s| {
                    let forced = st.forced(p);
                    let gate_passed = g.pass(s);
                    let dispatched = gate_passed || forced.is_some();
                    let best_score = s.scores.iter().copied().reduce(f32::max).filter(|_| dispatched);
                    // A frame the early gate stops has no gate probability (it never ran).
                    let ran = forced.is_some() || g.early.is_none_or(|t| s.early.is_some_and(|e| e > t));
                    let o = Outcome { dispatched, gate_passed, gate_prob: ran.then_some(s.prob), best_score };
                    (st.record(p, forced, o), dispatched)
                })
                .collect()
        })
        .collect()
}

/// The same stream live through `Cameras` (gated detector): per camera its reasons.
fn live(det: &Detector, p: &CameraPolicy, s: &Stream) -> Result<Vec<Vec<Reason>>, String> {
    let mut cams = Cameras::new(det, s.cams.len(), p.clone()).map_err(|e| e.to_string())?;
    let mut out = vec![Vec::new(); s.cams.len()];
    let steps = s.cams.iter().map(Vec::len).max().unwrap_or(0);
    for k in 0..steps {
        let tags: Vec<usize> = (0..s.cams.len()).filter(|&c| k < s.cams[c].len()).collect();
        let imgs: Vec<DynamicImage> = tags.iter().map(|&c| load(&s.cams[c][k])).collect::<Result<_, _>>()?;
        for f in cams.step(&tags, &imgs).map_err(|e| e.to_string())?.frames {
            let f = f.map_err(|e| e.to_string())?;
            out[f.camera].push(f.reason);
        }
    }
    Ok(out)
}

#[derive(Clone, Copy, Default)]
struct Metrics {
    person_frames: usize,
    person_skipped: usize,
    longest_person_skip: usize,
    counted: usize,
    lost: usize,
    empty_frames: usize,
    empty_skipped: usize,
    dispatched: usize,
    frames: usize,
}

fn metrics(p: &CameraPolicy, g: Gates, cams: &[Vec<Seen>]) -> Metrics {
    let mut m = Metrics::default();
    for (cam, dec) in cams.iter().zip(replay(p, g, cams)) {
        let mut run = 0;
        for (s, (_, dispatched)) in cam.iter().zip(dec) {
            let n = s.scores.iter().filter(|&&x| x >= COUNTED).count();
            m.frames += 1;
            m.dispatched += dispatched as usize;
            m.counted += n;
            m.lost += if dispatched { 0 } else { n };
            if s.person {
                m.person_frames += 1;
                m.person_skipped += !dispatched as usize;
                run = if dispatched { 0 } else { run + 1 };
                m.longest_person_skip = m.longest_person_skip.max(run);
            } else {
                run = 0;
                m.empty_frames += 1;
                m.empty_skipped += !dispatched as usize;
            }
        }
    }
    m
}

fn sweep(thr: f32) -> Vec<CameraPolicy> {
    let mut v = vec![CameraPolicy::off()];
    for max_skip in [None, Some(2), Some(4), Some(8)] {
        for hold in [0, 1, 2, 4, 8] {
            for hold_gate in [0.7f32, 0.9, 1.0] {
                if hold == 0 && (max_skip.is_none() || hold_gate < 1.0) {
                    continue;
                }
                v.push(CameraPolicy { hold, hold_score: COUNTED, hold_gate: hold_gate.max(thr), max_skip });
            }
        }
    }
    v.push(CameraPolicy::default());
    v
}

/// The goal of the issue: lost <= 0.5 % and no person skipped more than max_skip in a row.
fn meets(p: &CameraPolicy, m: &Metrics) -> bool {
    let bound = p.max_skip.map_or(0, |x| x as usize).max(1);
    m.lost * 200 <= m.counted && m.longest_person_skip <= bound
}

/// Longest watchdog bound a default may have: a camera showing a person is never left more than
/// 4 frames (0.4 s at 10 frames/s) without full detection, whatever the gate says.
const DEFAULT_MAX_SKIP: u32 = 4;

/// Safety first: among the policies that meet the goal with a watchdog of at most
/// `DEFAULT_MAX_SKIP`, the fewest person frames skipped, then the most empty frames skipped.
fn choose(policies: &[CameraPolicy], rows: &[Vec<Metrics>]) -> usize {
    let total = |r: &[Metrics], f: fn(&Metrics) -> usize| r.iter().map(f).sum::<usize>();
    let empty_share = |r: &[Metrics]| total(r, |m| m.empty_skipped) as f64 / total(r, |m| m.empty_frames).max(1) as f64;
    (0..policies.len())
        .filter(|&i| policies[i].max_skip.is_some_and(|m| m <= DEFAULT_MAX_SKIP))
        .filter(|&i| rows[i].iter().all(|m| meets(&policies[i], m)))
        .min_by(|&a, &b| {
            let skipped = |i: usize| total(&rows[i], |m| m.person_skipped);
            skipped(a).cmp(&skipped(b)).then(empty_share(&rows[b]).total_cmp(&empty_share(&rows[a]))).then(a.cmp(&b))
        })
        .unwrap_or(0)
}

fn words(p: &CameraPolicy) -> String {
    let skip = p.max_skip.map_or("-".into(), |m| m.to_string());
    format!("hold {}, hold_gate {:.2}, max_skip {skip}", p.hold, p.hold_gate)
}

fn pct(a: usize, b: usize) -> String {
    if b == 0 {
        "-".into()
    } else {
        format!("{:.1} %", 100.0 * a as f64 / b as f64)
    }
}

fn cells(m: &Metrics) -> [String; 5] {
    [
        format!("{} / {}", m.person_skipped, m.person_frames),
        m.longest_person_skip.to_string(),
        format!("{} / {} ({})", m.lost, m.counted, pct(m.lost, m.counted)),
        pct(m.empty_skipped, m.empty_frames),
        pct(m.dispatched, m.frames),
    ]
}

fn print_sweep(policies: &[CameraPolicy], rows: &[Vec<Metrics>], streams: &[Stream]) {
    println!("\nsweep (all streams together; goal: lost <= 0.5 % on each stream, person runs <= max_skip)");
    println!("| policy | person frames skipped | longest person skip | dets >= 0.5 lost | empty skipped | dispatched | goal |");
    println!("|---|---|---|---|---|---|---|");
    for (p, r) in policies.iter().zip(rows) {
        let mut t = Metrics::default();
        for m in r {
            t.person_frames += m.person_frames;
            t.person_skipped += m.person_skipped;
            t.longest_person_skip = t.longest_person_skip.max(m.longest_person_skip);
            t.counted += m.counted;
            t.lost += m.lost;
            t.empty_frames += m.empty_frames;
            t.empty_skipped += m.empty_skipped;
            t.dispatched += m.dispatched;
            t.frames += m.frames;
        }
        let ok = p.max_skip.is_some() && r.iter().all(|m| meets(p, m));
        println!("| {} | {} | {} |", words(p), cells(&t).join(" | "), if ok { "yes" } else { "no" });
    }
    let _ = streams;
}

fn print_pair(streams: &[Stream], off: &[Metrics], on: &[Metrics]) {
    println!(
        "| stream | person frames skipped | longest person skip | dets >= 0.5 lost | empty skipped | dispatched |"
    );
    println!("|---|---|---|---|---|---|");
    for ((s, a), b) in streams.iter().zip(off).zip(on) {
        let (a, b) = (cells(a), cells(b));
        let pair: Vec<String> = a.iter().zip(&b).map(|(x, y)| format!("{x} \\| {y}")).collect();
        println!("| {} | {} |", s.name, pair.join(" | "));
    }
}
