//! The six-camera demo: one batch of six synchronized frames (the robot's ring of cameras)
//! through the gated detector, written as annotated PNGs.
//!
//! ```sh
//! cargo run --release --example six_cam                       # shipped frames -> out/six_cam/
//! cargo run --release --example six_cam -- a.jpg b.jpg c.jpg d.jpg e.jpg f.jpg
//! cargo run --release --example six_cam -- --frames DIR --out DIR --gate-threshold 0.4
//! cargo run --release --example six_cam -- --sequence DIR     # DIR/cam0/ ... DIR/cam5/
//! ```
//!
//! Writes `cam0.png` ... `cam5.png` (each frame at its own size with boxes, scores, labels and a
//! banner: camera, gate probability, dispatched or skipped), `overview.png` (the six frames
//! laid out like the cameras around the robot, with the batch's timing) and `summary.json`
//! (what was drawn, for tools and tests). On stdout: a table per camera, then the time of the
//! paper's default SSD (no gate) against the gated detector on the same batch.
//!
//! `tests/six_cam.rs` includes this file as a module and calls [`run`].

use std::path::{Path, PathBuf};

use gated_ssd::draw::{draw_text, fill, frame_rect, text_width, FontRef, Fonts};
use gated_ssd::{
    CameraPolicy, Cameras, Detection, Detector, DetectorOptions, Frame, GateMode, GpuContext, Reason, Timing,
};
use image::{Rgb, RgbImage};
use serde_json::json;

/// Camera names, in frame order (cam0 ... cam5), and where each looks (degrees clockwise from
/// the robot's heading), for the overview.
pub const CAMERAS: [(&str, f32); 6] = [
    ("front-left", -30.0),
    ("front-right", 30.0),
    ("left", -90.0),
    ("right", 90.0),
    ("rear-left", -150.0),
    ("rear-right", 150.0),
];

pub const DEFAULT_OUT: &str = "out/six_cam";
pub const DEFAULT_SCORE: f32 = 0.5;
/// Timed runs per mode: on a shared 2-vCPU host the medians of 5 interleaved runs still swung
/// from -14 % to +28 % gated vs default between two demo runs; 9 cost about 3 s more.
pub const DEFAULT_RUNS: usize = 9;

pub const USAGE: &str = "\
six_cam: the six-camera demo (gated EfficientNet-B0 SSD300), writing annotated PNGs

cargo run --release --example six_cam -- [OPTIONS] [IMAGE x6]

  IMAGE x6             six frames in camera order: front-left, front-right, left, right,
                       rear-left, rear-right (default: the shipped demo frames,
                       examples/six_cam/frames/ of this checkout, or frames/ beside
                       the executable or in ../share/gated-ssd/)
  --frames DIR         the six image files of DIR, sorted by name
  --sequence DIR       synchronized frames DIR/cam0/ ... DIR/cam5/ (same count in each,
                       sorted by name), one batch per step: OUT/step0000/cam0.png ...;
                       per-camera memory (gated_ssd::Cameras, default policy): a camera
                       stays dispatched a few frames after a person, and is never
                       skipped more than max_skip frames in a row
  --no-memory          with --sequence: judge every frame alone (the paper's gate)
  --out DIR            output folder (default out/six_cam)
  --weights FILE       safetensors weights (default: GATED_SSD_WEIGHTS, else
                       person.safetensors beside the executable or in
                       ../share/gated-ssd/, else weights/person.safetensors of this
                       checkout)
  --gate-threshold P   dispatch frames whose person probability is above P
                       (default: the weights' recommended value, else 0.5)
  --no-gate            send every frame through extras and heads (gate still reported)
  --score-threshold S  draw and list detections scoring above S (default: the weights'
                       recommended `score_threshold`, else 0.5)
  --max-detections N   at most N detections per frame, best first (default 200)
  --runs N             timed runs per mode for default SSD vs gated, after a warm-up
                       (default 9, interleaved; 0 skips the comparison; not done with --sequence)

Writes camN.png, overview.png and summary.json. Exit status: 0 on success, 1 when a frame is
missing or unreadable or the number of frames is wrong, 2 on a usage, weights or GPU error.";

/// Why the demo stopped: the message for stderr and the exit status.
#[derive(Debug)]
pub struct Failure {
    pub code: i32,
    pub message: String,
}

fn usage(m: impl Into<String>) -> Failure {
    Failure { code: 2, message: m.into() }
}

fn frame_error(m: impl Into<String>) -> Failure {
    Failure { code: 1, message: m.into() }
}

#[allow(dead_code)] // `tests/six_cam.rs` includes this file and calls `run` instead.
fn main() {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    if let Err(f) = run(&argv) {
        eprintln!("six_cam: error: {}", f.message);
        if f.code == 2 && f.message.starts_with("usage") {
            eprintln!("{USAGE}");
        }
        std::process::exit(f.code);
    }
}

// ---- options --------------------------------------------------------------------------

struct Options {
    images: Vec<PathBuf>,
    frames: Option<PathBuf>,
    sequence: Option<PathBuf>,
    out: PathBuf,
    /// Explicit `--weights`; without it, `gated_ssd::locate` finds them.
    weights: Option<PathBuf>,
    gate_threshold: Option<f32>,
    no_gate: bool,
    /// `--sequence` without per-camera memory (every frame judged alone).
    no_memory: bool,
    score: Option<f32>,
    max_detections: Option<usize>,
    runs: usize,
}

fn parse(argv: &[String]) -> Result<Option<Options>, Failure> {
    let mut o = Options {
        images: Vec::new(),
        frames: None,
        sequence: None,
        out: PathBuf::from(DEFAULT_OUT),
        weights: None,
        gate_threshold: None,
        no_gate: false,
        no_memory: false,
        score: None,
        max_detections: None,
        runs: DEFAULT_RUNS,
    };
    let mut it = argv.iter();
    let mut positional_only = false;
    while let Some(arg) = it.next() {
        if positional_only || !arg.starts_with("--") {
            o.images.push(PathBuf::from(arg));
            continue;
        }
        if arg == "--" {
            positional_only = true;
            continue;
        }
        let (name, inline) = match arg[2..].split_once('=') {
            Some((n, v)) => (n, Some(v.to_string())),
            None => (&arg[2..], None),
        };
        let mut value = || -> Result<String, Failure> {
            match &inline {
                Some(v) => Ok(v.clone()),
                None => it.next().cloned().ok_or_else(|| usage(format!("usage: --{name} needs a value"))),
            }
        };
        match name {
            "help" => return Ok(None),
            "no-gate" => o.no_gate = true,
            "no-memory" => o.no_memory = true,
            "frames" => o.frames = Some(value()?.into()),
            "sequence" => o.sequence = Some(value()?.into()),
            "out" => o.out = value()?.into(),
            "weights" => o.weights = Some(value()?.into()),
            "gate-threshold" => o.gate_threshold = Some(unit(name, &value()?)?),
            "score-threshold" => o.score = Some(unit(name, &value()?)?),
            "runs" => o.runs = count(name, &value()?)?,
            "max-detections" => o.max_detections = Some(count(name, &value()?)?),
            _ => return Err(usage(format!("usage: unknown option --{name}"))),
        }
        if inline.is_some() && (name == "no-gate" || name == "no-memory") {
            return Err(usage(format!("usage: --{name} takes no value")));
        }
    }
    let sources = [!o.images.is_empty(), o.frames.is_some(), o.sequence.is_some()];
    if sources.iter().filter(|&&s| s).count() > 1 {
        return Err(usage("usage: give six images, --frames DIR or --sequence DIR, not several"));
    }
    if o.no_gate && o.gate_threshold.is_some() {
        return Err(usage("usage: --no-gate and --gate-threshold exclude each other"));
    }
    Ok(Some(o))
}

fn count(name: &str, v: &str) -> Result<usize, Failure> {
    v.parse().map_err(|_| usage(format!("usage: --{name}: {v:?} is not a count")))
}

fn unit(name: &str, v: &str) -> Result<f32, Failure> {
    match v.parse::<f32>() {
        Ok(x) if (0.0..=1.0).contains(&x) => Ok(x),
        _ => Err(usage(format!("usage: --{name}: {v:?} is not a number in [0, 1]"))),
    }
}

/// The frames folder: `--frames DIR`, else the demo frames found by `gated_ssd::locate`'s rule
/// (beside the executable, else this checkout's `examples/six_cam/frames`).
fn frames_dir(explicit: Option<&Path>) -> Result<PathBuf, Failure> {
    gated_ssd::locate::demo_frames(explicit, &[]).map_err(|e| frame_error(format!("{e} (or pass --frames DIR)")))
}

/// The weights: `--weights FILE`, else found by `gated_ssd::locate`'s rule (GATED_SSD_WEIGHTS,
/// beside the executable, this checkout's `weights/person.safetensors`).
fn weights_path(explicit: Option<&Path>) -> Result<PathBuf, Failure> {
    let missing = |what: String| {
        usage(format!(
            "{what}. weights/person.safetensors is the trained person detector \
             (tools/train produces it, weights/README.md describes it); pass --weights FILE \
             for another file, e.g. random test weights from \
             `python3 tools/fixtures/make_goldens.py --write-weights /tmp/synth.safetensors` \
             (then pick --gate-threshold near their gate probabilities, about 0.45)"
        ))
    };
    let path = gated_ssd::locate::weights(explicit, &[]).map_err(|e| missing(e.to_string()))?;
    if !path.exists() {
        return Err(missing(format!("weights {} not found", path.display())));
    }
    Ok(path)
}

// ---- frames ---------------------------------------------------------------------------

/// Decoding refuses images whose pixels would need more than this (about 16k x 16k RGBA).
fn decode(path: &Path) -> Result<RgbImage, Failure> {
    let err = |why: String| frame_error(format!("frame {}: {why}", path.display()));
    if !path.exists() {
        return Err(err("no such file".into()));
    }
    let img = gated_ssd::image_file::open(path).map_err(|e| match e {
        gated_ssd::Error::ImageFile { reason, .. } => err(format!("cannot decode: {reason}")),
        other => err(other.to_string()),
    })?;
    if img.width() == 0 || img.height() == 0 {
        return Err(err("the image has no pixels".into()));
    }
    Ok(img.to_rgb8())
}

/// Image files of a folder (by extension), sorted by name.
fn image_files(dir: &Path) -> Result<Vec<PathBuf>, Failure> {
    let rd = std::fs::read_dir(dir).map_err(|e| frame_error(format!("frames folder {}: {e}", dir.display())))?;
    let mut files: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && image::ImageFormat::from_path(p).is_ok())
        .collect();
    files.sort();
    Ok(files)
}

fn check_six(paths: &[PathBuf], from: &str) -> Result<(), Failure> {
    if paths.len() == 6 {
        return Ok(());
    }
    let names: Vec<String> = CAMERAS.iter().map(|c| c.0.to_string()).collect();
    let found: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    Err(frame_error(format!(
        "{from}: expected 6 frames, one per camera ({}), got {}{}",
        names.join(", "),
        paths.len(),
        if found.is_empty() { String::new() } else { format!(": {}", found.join(", ")) }
    )))
}

/// The synchronized steps of `--sequence DIR`: `steps[s][c]` is camera c's frame at step s.
fn sequence_steps(dir: &Path) -> Result<Vec<Vec<PathBuf>>, Failure> {
    let mut per_cam = Vec::new();
    for c in 0..6 {
        let sub = dir.join(format!("cam{c}"));
        if !sub.is_dir() {
            return Err(frame_error(format!(
                "--sequence {}: no folder {} (it needs cam0/ ... cam5/, one per camera)",
                dir.display(),
                sub.display()
            )));
        }
        per_cam.push(image_files(&sub)?);
    }
    let n = per_cam[0].len();
    if n == 0 {
        return Err(frame_error(format!(
            "--sequence {}: {} holds no image files",
            dir.display(),
            dir.join("cam0").display()
        )));
    }
    for (c, files) in per_cam.iter().enumerate() {
        if files.len() != n {
            return Err(frame_error(format!(
                "--sequence {}: cam{c}/ has {} frames but cam0/ has {n}; synchronized \
                 cameras need the same number of frames",
                dir.display(),
                files.len()
            )));
        }
    }
    Ok((0..n).map(|s| per_cam.iter().map(|f| f[s].clone()).collect()).collect())
}

// ---- the run --------------------------------------------------------------------------

/// Median wall-clock times of the timing runs, per mode, and the fastest and slowest batch of
/// each (on a shared host the spread says how far to trust the difference of the medians).
#[derive(Debug, Clone)]
pub struct Comparison {
    pub runs: usize,
    pub default_ssd: Timing,
    pub gated: Timing,
    pub default_range_ms: (f64, f64),
    pub gated_range_ms: (f64, f64),
}

struct Setup {
    det: Detector,
    mode: GateMode,
    adapter: String,
    /// Adapter name and backend, for the overview.
    adapter_short: String,
    score: f32,
    weights: PathBuf,
    fonts: Fonts,
    /// `--sequence`: the memory policy, and each camera's reason in the current step.
    policy: CameraPolicy,
    reasons: Vec<Reason>,
}

/// Run the demo with command-line arguments (without the program name). Returns the output
/// folder.
pub fn run(argv: &[String]) -> Result<PathBuf, Failure> {
    let Some(o) = parse(argv)? else {
        println!("{USAGE}");
        return Ok(PathBuf::new());
    };
    // Frames first: a wrong path is reported before any GPU work.
    let steps: Vec<Vec<PathBuf>> = if let Some(dir) = &o.sequence {
        sequence_steps(dir)?
    } else {
        let paths = if !o.images.is_empty() {
            o.images.clone()
        } else {
            let dir = frames_dir(o.frames.as_deref())?;
            let files = image_files(&dir)?;
            check_six(&files, &format!("--frames {}", dir.display()))?;
            files
        };
        check_six(&paths, "the command line")?;
        vec![paths]
    };
    let first: Vec<RgbImage> = steps[0].iter().map(|p| decode(p)).collect::<Result<_, _>>()?;

    let weights = weights_path(o.weights.as_deref())?;
    let ctx = GpuContext::new().map_err(|e| usage(e.to_string()))?;
    let adapter = ctx.report().to_string();
    let adapter_short = format!("{}, {}", ctx.report().name, ctx.report().backend);
    let mode = if o.no_gate { GateMode::Ungated } else { GateMode::Gated };
    let mut opts = DetectorOptions {
        gate_threshold: o.gate_threshold,
        gate: mode,
        max_batch: 6,
        profile: true,
        ..Default::default()
    };
    if let Some(n) = o.max_detections {
        opts.postprocess.max_detections = n;
    }
    // Detections are drawn from the score asked for, else the one the weights recommend.
    let load = |opts: DetectorOptions| {
        let fail = |e: gated_ssd::Error| usage(format!("{}: {e}", weights.display()));
        let mut det = Detector::from_path(ctx.clone(), &weights, opts).map_err(fail)?;
        let score = o.score.or(det.info().score_threshold).unwrap_or(DEFAULT_SCORE);
        det.set_score_threshold(score).map_err(fail)?;
        Ok::<_, Failure>(det)
    };
    let mut det = load(opts.clone())?;
    // GPU timestamps are a nicety: if the first batch fails with them, go on without.
    let first_result = match detect_with(&det, &first) {
        Ok(r) => r,
        Err((e, lost)) => {
            if lost {
                return Err(e);
            }
            let text = e.message.trim_start_matches("running the detector: ");
            let lines: Vec<&str> = text.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
            eprintln!(
                "note: GPU timestamps failed here ({} ... {}); timing without them",
                lines.first().unwrap_or(&""),
                lines.last().unwrap_or(&"")
            );
            opts.profile = false;
            det = load(opts)?;
            detect_with(&det, &first).map_err(|e| e.0)?
        }
    };
    for note in &det.info().notes {
        eprintln!("note: {}: {note}", weights.display());
    }
    if det.max_batch() < 6 {
        eprintln!(
            "note: this adapter's limits allow {} frames per GPU batch; the six frames run in \
             several batches",
            det.max_batch()
        );
    }
    let mut s = Setup {
        score: det.options().postprocess.score_threshold,
        det,
        mode,
        adapter,
        adapter_short,
        weights: weights.clone(),
        fonts: Fonts::load(),
        policy: if o.no_memory { CameraPolicy::off() } else { CameraPolicy::default() },
        reasons: Vec::new(),
    };
    std::fs::create_dir_all(&o.out).map_err(|e| usage(format!("--out {}: {e}", o.out.display())))?;

    if o.sequence.is_some() {
        // The first batch was the warm-up and timestamp probe; step 0 runs again through
        // `Cameras`, so its decision carries memory like every other step's.
        run_sequence(&mut s, &steps, first, &o.out)?;
    } else {
        run_single(&mut s, &steps[0], first, first_result, &o.out, o.runs)?;
    }
    Ok(o.out)
}

type Detected = (Vec<Frame>, Timing);

fn detect(s: &Setup, imgs: &[RgbImage]) -> Result<Detected, Failure> {
    detect_with(&s.det, imgs).map_err(|e| e.0)
}

/// One batch; on failure also whether the device was lost.
fn detect_with(det: &Detector, imgs: &[RgbImage]) -> Result<Detected, (Failure, bool)> {
    let fail = |e: gated_ssd::Error| {
        let lost = e.is_device_lost();
        (usage(format!("running the detector: {e}")), lost)
    };
    let report = det.run(imgs, false).map_err(fail)?;
    let frames = report.frames.into_iter().collect::<Result<Vec<_>, _>>().map_err(fail)?;
    Ok((frames, report.timing))
}

fn run_single(
    s: &mut Setup,
    paths: &[PathBuf],
    imgs: Vec<RgbImage>,
    (frames, first_timing): Detected,
    out: &Path,
    runs: usize,
) -> Result<(), Failure> {
    let comparison = if runs > 0 { Some(compare(s, &imgs, runs)?) } else { None };
    let timing = comparison.as_ref().map(|c| c.gated.clone()).unwrap_or(first_timing);
    print_table(s, paths, &frames);
    if let Some(c) = &comparison {
        print_comparison(s, c);
    }
    write_outputs(s, paths, &imgs, &frames, &timing, comparison.as_ref(), out, None)?;
    println!("wrote {}: cam0.png ... cam5.png, overview.png, summary.json", out.display());
    Ok(())
}

fn run_sequence(s: &mut Setup, steps: &[Vec<PathBuf>], first: Vec<RgbImage>, out: &Path) -> Result<(), Failure> {
    let n = steps.len();
    let mut step_ms = Vec::with_capacity(n);
    let mut dispatched = [0usize; 6];
    let mut drawn = [0usize; 6];
    let mut first = Some(first);
    let mut reasons = [[0usize; 4]; 6];
    let mut cams = Cameras::new(&s.det, 6, s.policy.clone()).map_err(|e| usage(e.to_string()))?;
    let bar = progress_bar(n as u64);
    for (k, paths) in steps.iter().enumerate() {
        let imgs = match first.take() {
            Some(f) => f,
            None => paths.iter().map(|p| decode(p)).collect::<Result<_, _>>()?,
        };
        let (frames, timing) = step(&mut cams, &imgs)?;
        s.reasons = frames.iter().map(|f| f.reason).collect();
        let frames: Vec<Frame> = frames.into_iter().map(|f| f.frame).collect();
        for (c, r) in s.reasons.iter().enumerate() {
            reasons[c][REASONS.iter().position(|x| x == r).unwrap_or(3)] += 1;
        }
        let dir = out.join(format!("step{k:04}"));
        std::fs::create_dir_all(&dir).map_err(|e| usage(format!("{}: {e}", dir.display())))?;
        write_outputs(s, paths, &imgs, &frames, &timing, None, &dir, Some((k, n)))?;
        let d = frames.iter().filter(|f| f.dispatched).count();
        for (c, f) in frames.iter().enumerate() {
            dispatched[c] += f.dispatched as usize;
            drawn[c] += f.detections.len();
        }
        step_ms.push(timing.total_ms);
        bar.suspend(|| {
            eprintln!(
                "step {}/{n}: {d} of 6 dispatched, {} detections, {:.0} ms -> {}",
                k + 1,
                frames.iter().map(|f| f.detections.len()).sum::<usize>(),
                timing.total_ms,
                dir.display()
            )
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!("adapter: {}", s.adapter);
    println!("{n} steps of 6 frames, {}; detections drawn at score > {:.2}", gate_words(s), s.score);
    println!("memory: {}", memory_words(&s.policy));
    println!("{:<18} {:>12} {:>12}   gate / hold / watchdog / skipped", "camera", "dispatched", "detections");
    for (c, (name, _)) in CAMERAS.iter().enumerate() {
        let [g, h, w, k] = reasons[c];
        let cam = format!("cam{c} {name}");
        println!("{cam:<18} {:>5} of {:<4} {:>12}   {g} / {h} / {w} / {k}", dispatched[c], n, drawn[c]);
    }
    println!("time per step (the whole batch, host wall clock): median {:.1} ms", median(&step_ms));
    println!(
        "wrote {}: step0000/ ... step{:04}/ (cam0.png ... cam5.png, overview.png, summary.json)",
        out.display(),
        n - 1
    );
    Ok(())
}

const REASONS: [Reason; 4] = [Reason::Gate, Reason::Hold, Reason::Watchdog, Reason::Skipped];

/// One `--sequence` step of the six cameras through the per-camera memory.
fn step(cams: &mut Cameras, imgs: &[RgbImage]) -> Result<(Vec<gated_ssd::CameraFrame>, Timing), Failure> {
    let fail = |e: gated_ssd::Error| usage(format!("running the detector: {e}"));
    let r = cams.step(&[0, 1, 2, 3, 4, 5], imgs).map_err(fail)?;
    let frames = r.frames.into_iter().collect::<Result<Vec<_>, _>>().map_err(fail)?;
    Ok((frames, r.timing))
}

fn memory_words(p: &CameraPolicy) -> String {
    match p.max_skip {
        None if p.hold == 0 => "off (--no-memory): every frame judged alone".into(),
        m => format!(
            "hold {} frames after a detection >= {:.2} or p(person) > {:.2}; watchdog after {} skipped",
            p.hold,
            p.hold_score,
            p.hold_gate,
            m.map_or("-".into(), |m| m.to_string())
        ),
    }
}

/// A bar over the `--sequence` steps on stderr, hidden when stderr is not a terminal (logs and
/// CI see only the per-step lines).
fn progress_bar(steps: u64) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let style = indicatif::ProgressStyle::with_template("{msg:>8} [{bar:32}] {pos}/{len} eta {eta}")
        .map(|s| s.progress_chars("=> "))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    indicatif::ProgressBar::with_draw_target(Some(steps), indicatif::ProgressDrawTarget::stderr())
        .with_style(style)
        .with_message("steps")
}

/// Default SSD (`GateMode::Off`) against the gated detector on the same batch: a warm-up of
/// each, then `runs` interleaved runs of both; medians.
fn compare(s: &mut Setup, imgs: &[RgbImage], runs: usize) -> Result<Comparison, Failure> {
    let mut off = Vec::with_capacity(runs);
    let mut gated = Vec::with_capacity(runs);
    let warm = s.mode != GateMode::Gated; // the drawn run already warmed the gated path
    for (mode, warmup) in [(GateMode::Off, true), (GateMode::Gated, warm)] {
        if warmup {
            s.det.set_gate_mode(mode);
            detect(s, imgs)?;
        }
    }
    for _ in 0..runs {
        s.det.set_gate_mode(GateMode::Gated);
        gated.push(detect(s, imgs)?.1);
        s.det.set_gate_mode(GateMode::Off);
        off.push(detect(s, imgs)?.1);
    }
    s.det.set_gate_mode(s.mode);
    let range = |ts: &[Timing]| {
        ts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), t| (lo.min(t.total_ms), hi.max(t.total_ms)))
    };
    Ok(Comparison {
        runs,
        default_range_ms: range(&off),
        gated_range_ms: range(&gated),
        default_ssd: median_timing(&off),
        gated: median_timing(&gated),
    })
}

fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

/// Per-field medians (each field on its own; counts from the first run). The update syntax
/// keeps fields that later versions of `Timing` add.
#[allow(clippy::needless_update)]
fn median_timing(ts: &[Timing]) -> Timing {
    let f = |g: fn(&Timing) -> f64| median(&ts.iter().map(g).collect::<Vec<_>>());
    let mut gpu = std::collections::BTreeMap::new();
    for k in ts[0].gpu_ms.keys() {
        let v: Vec<f64> = ts.iter().filter_map(|t| t.gpu_ms.get(k).copied()).collect();
        gpu.insert(*k, median(&v));
    }
    Timing {
        frames: ts[0].frames,
        dispatched: ts[0].dispatched,
        batches: ts[0].batches,
        prepare_ms: f(|t| t.prepare_ms),
        backbone_gate_ms: f(|t| t.backbone_gate_ms),
        decide_ms: f(|t| t.decide_ms),
        heads_ms: f(|t| t.heads_ms),
        postprocess_ms: f(|t| t.postprocess_ms),
        total_ms: f(|t| t.total_ms),
        gpu_ms: gpu,
        ..ts[0].clone()
    }
}

fn gate_words(s: &Setup) -> String {
    match s.mode {
        GateMode::Gated if s.det.has_early_gate() => format!(
            "early gate threshold {:.3}, gate threshold {:.2}",
            s.det.early_gate_threshold(),
            s.det.gate_threshold()
        ),
        GateMode::Gated => format!("gate threshold {:.2}", s.det.gate_threshold()),
        _ => "gate off (--no-gate): every frame dispatched".into(),
    }
}

/// Whether the early gate stopped the frame (the gate never ran on it).
fn stopped_early(f: &Frame) -> bool {
    f.early_gate_prob.is_some() && f.gate_prob.is_none()
}

/// The frame's gate probabilities in words: `p(person) 0.91 · early 0.85`, `early p(person) 0.00`.
fn prob_words(f: &Frame, digits: usize) -> String {
    match (f.gate_prob, f.early_gate_prob) {
        (Some(p), Some(e)) => format!("p(person) {p:.digits$} · early {e:.digits$}"),
        (Some(p), None) => format!("p(person) {p:.digits$}"),
        (None, Some(e)) => format!("early p(person) {e:.digits$}"),
        (None, None) => "p(person) -".into(),
    }
}

fn decision(s: &Setup, c: usize, f: &Frame) -> &'static str {
    match s.reasons.get(c) {
        Some(Reason::Hold) => return "dispatched (hold)",
        Some(Reason::Watchdog) => return "dispatched (watchdog)",
        _ => {}
    }
    match (s.mode, f.dispatched) {
        (GateMode::Gated, true) => "dispatched",
        (GateMode::Gated, false) if stopped_early(f) => "skipped by early gate",
        (GateMode::Gated, false) => "skipped by gate",
        _ => "dispatched (gate off)",
    }
}

fn count_words(dets: &[Detection]) -> String {
    if dets.is_empty() {
        return "none".into();
    }
    let mut counts: Vec<(&str, usize)> = Vec::new();
    for d in dets {
        match counts.iter_mut().find(|c| c.0 == d.label) {
            Some(c) => c.1 += 1,
            None => counts.push((&d.label, 1)),
        }
    }
    counts.iter().map(|(l, n)| format!("{n} {l}")).collect::<Vec<_>>().join(", ")
}

fn print_table(s: &Setup, paths: &[PathBuf], frames: &[Frame]) {
    let i = s.det.info();
    println!("adapter: {}", s.adapter);
    println!(
        "weights: {} ({}, classes {}), {}; detections drawn at score > {:.2}",
        s.weights.display(),
        i.arch,
        i.classes.join(", "),
        gate_words(s),
        s.score
    );
    println!();
    println!("{:<18} {:<26} {:>30}  {:<22} detections", "camera", "frame", "gates", "decision");
    for (c, f) in frames.iter().enumerate() {
        let name = paths[c].file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let p = prob_words(f, 3);
        println!(
            "{:<18} {:<26} {:>30}  {:<22} {}",
            format!("cam{c} {}", CAMERAS[c].0),
            format!("{name} {}x{}", f.width, f.height),
            p,
            decision(s, c, f),
            if f.dispatched { count_words(&f.detections) } else { "-".into() }
        );
    }
    println!();
}

fn print_comparison(s: &Setup, c: &Comparison) {
    let (o, g) = (&c.default_ssd, &c.gated);
    println!(
        "timing of this batch ({} frames), median of {} runs after a warm-up, on {}:",
        g.frames, c.runs, s.adapter
    );
    let (od, gd) = (c.default_range_ms, c.gated_range_ms);
    println!(
        "  default SSD (no gate)  {:>9.1} ms   (runs {:.1}-{:.1})   all {} frames through extras + heads",
        o.total_ms, od.0, od.1, o.frames
    );
    let saved = 100.0 * (1.0 - g.total_ms / o.total_ms);
    println!(
        "  gated                  {:>9.1} ms   (runs {:.1}-{:.1})   {} of {} dispatched ({:.2}), {:+.1}% vs default",
        g.total_ms,
        gd.0,
        gd.1,
        g.dispatched,
        g.frames,
        s.det.gate_threshold(),
        -saved
    );
    println!(
        "    gated stages: prepare {:.1}, backbone+gate {:.1}, decide {:.1}, extras+heads {:.1}, \
         postprocess {:.1} ms",
        g.prepare_ms, g.backbone_gate_ms, g.decide_ms, g.heads_ms, g.postprocess_ms
    );
    if !o.gpu_ms.is_empty() || !g.gpu_ms.is_empty() {
        let line = |t: &Timing| t.gpu_ms.iter().map(|(k, v)| format!("{k} {v:.1}")).collect::<Vec<_>>().join(", ");
        println!("  GPU time (timestamp queries, ms):");
        println!("    default SSD: {}", line(o));
        println!("    gated:       {}", line(g));
    }
    println!();
}

// ---- outputs --------------------------------------------------------------------------

#[allow(clippy::too_many_arguments)]
fn write_outputs(
    s: &Setup,
    paths: &[PathBuf],
    imgs: &[RgbImage],
    frames: &[Frame],
    timing: &Timing,
    comparison: Option<&Comparison>,
    out: &Path,
    step: Option<(usize, usize)>,
) -> Result<(), Failure> {
    let save = |img: &RgbImage, name: &str| -> Result<(), Failure> {
        let p = out.join(name);
        img.save(&p).map_err(|e| usage(format!("writing {}: {e}", p.display())))
    };
    let mut cams = Vec::new();
    for (c, (img, f)) in imgs.iter().zip(frames).enumerate() {
        let mut canvas = img.clone();
        let style = Style::for_width(canvas.width());
        let banner = banner_lines(s, c, f, step);
        let drawn = annotate(&mut canvas, &s.fonts, &style, f, 1.0, &banner);
        save(&canvas, &format!("cam{c}.png"))?;
        cams.push(json!({
            "index": c,
            "camera": CAMERAS[c].0,
            "source": paths[c].display().to_string(),
            "png": format!("cam{c}.png"),
            "width": f.width,
            "height": f.height,
            "gate_prob": f.gate_prob,
            "early_gate_prob": f.early_gate_prob,
            "dispatched": f.dispatched,
            "decision": decision(s, c, f),
            "banner_height": drawn.banner_height,
            "line_width": style.line,
            "detections": f.detections.iter().zip(&drawn.rects).map(|(d, r)| json!({
                "box": d.bbox,
                "rect": r,
                "color": box_color(d.class_id),
                "score": d.score,
                "label": d.label,
                "class_id": d.class_id,
            })).collect::<Vec<_>>(),
        }));
    }
    let sheet = overview(s, imgs, frames, timing, comparison, step);
    save(&sheet, "overview.png")?;
    let t = |t: &Timing| {
        json!({
            "frames": t.frames, "dispatched": t.dispatched, "total_ms": t.total_ms,
            "prepare_ms": t.prepare_ms, "backbone_gate_ms": t.backbone_gate_ms,
            "decide_ms": t.decide_ms, "heads_ms": t.heads_ms,
            "postprocess_ms": t.postprocess_ms, "gpu_ms": t.gpu_ms,
        })
    };
    let summary = json!({
        "adapter": s.adapter,
        "weights": s.weights.display().to_string(),
        "gate_mode": match s.mode { GateMode::Gated => "gated", _ => "ungated" },
        "gate_threshold": s.det.gate_threshold(),
        "early_gate_threshold": s.det.has_early_gate().then(|| s.det.early_gate_threshold()),
        "score_threshold": s.score,
        "step": step.map(|x| x.0),
        "cameras": cams,
        "timing": t(timing),
        "comparison": comparison.map(|c| json!({
            "runs": c.runs,
            "default_ssd": t(&c.default_ssd),
            "gated": t(&c.gated),
            "default_ssd_range_ms": [c.default_range_ms.0, c.default_range_ms.1],
            "gated_range_ms": [c.gated_range_ms.0, c.gated_range_ms.1],
        })),
    });
    let p = out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).expect("JSON of plain values");
    std::fs::write(&p, text + "\n").map_err(|e| usage(format!("writing {}: {e}", p.display())))
}

struct BannerLines {
    title: String,
    status: String,
    status_color: Rgb<u8>,
    detail: String,
}

fn banner_lines(s: &Setup, c: usize, f: &Frame, step: Option<(usize, usize)>) -> BannerLines {
    let p = prob_words(f, 2);
    let step = step.map_or(String::new(), |(k, _)| format!("step {k} · "));
    let status_color = match (s.mode, f.dispatched) {
        (GateMode::Gated, false) => SKIPPED,
        _ => DISPATCHED,
    };
    let detail = if f.dispatched {
        format!(
            "{step}{} · boxes drawn at score > {:.2}",
            match f.detections.len() {
                0 => "no detections".to_string(),
                1 => "1 detection".to_string(),
                n => format!("{n} detections"),
            },
            s.score
        )
    } else if stopped_early(f) {
        let t = s.det.early_gate_threshold();
        format!("{step}early p(person) ≤ early gate threshold {t:.3}: no features.6-8, gate, extras, heads or NMS")
    } else {
        format!("{step}p(person) ≤ gate threshold {:.2}: no extras, heads or NMS", s.det.gate_threshold())
    };
    BannerLines {
        title: format!("cam{c} {}   {p}", CAMERAS[c].0),
        status: decision(s, c, f).to_string(),
        status_color,
        detail,
    }
}

// ---- drawing --------------------------------------------------------------------------

const DISPATCHED: Rgb<u8> = Rgb([40, 200, 90]);
const SKIPPED: Rgb<u8> = Rgb([235, 150, 30]);
const OUTLINE: Rgb<u8> = Rgb([0, 0, 0]);
const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BG: Rgb<u8> = Rgb([22, 24, 28]);

/// The bright inner line of a class's boxes (drawn on a black outline).
pub fn box_color(class_id: usize) -> [u8; 3] {
    const PALETTE: [[u8; 3]; 6] =
        [[255, 221, 0], [0, 230, 255], [255, 64, 200], [120, 255, 60], [255, 120, 40], [160, 120, 255]];
    PALETTE[class_id.saturating_sub(1) % PALETTE.len()]
}

/// Sizes that scale with the image.
struct Style {
    /// Text size of the banner's first line, px.
    text: f32,
    /// Text size of box labels and the banner's second line, px.
    small: f32,
    /// Width of the bright box line, px (plus 1 px black on each side).
    line: u32,
    pad: u32,
}

impl Style {
    fn for_width(w: u32) -> Self {
        let text = (w as f32 / 38.0).clamp(12.0, 30.0).round();
        Style {
            text,
            small: (text * 0.8).round().max(11.0),
            line: ((w as f32 / 320.0).round() as u32).clamp(2, 6),
            pad: (text * 0.3).round() as u32,
        }
    }
}

struct Drawn {
    banner_height: u32,
    /// Integer rectangles as drawn, [x1, y1, x2, y2] inclusive: the bright line starts at
    /// these edges and runs `line` px inwards.
    rects: Vec<[i64; 4]>,
}

/// Draw the detections (scaled by `scale` from frame pixels to `img` pixels) and the banner.
fn annotate(img: &mut RgbImage, fonts: &Fonts, st: &Style, f: &Frame, scale: f32, banner: &BannerLines) -> Drawn {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let t = st.line as i64;
    let rects: Vec<[i64; 4]> = f
        .detections
        .iter()
        .map(|d| {
            let b = d.bbox.map(|v| (v * scale).round() as i64);
            let x0 = b[0].clamp(0, w - 1);
            let y0 = b[1].clamp(0, h - 1);
            [x0, y0, b[2].clamp(x0, w - 1), b[3].clamp(y0, h - 1)]
        })
        .collect();
    // All black outlines first, then all bright lines, then the labels: an outline never
    // covers another box's bright line.
    for r in &rects {
        let [x0, y0, x1, y1] = *r;
        frame_rect(img, [x0 - 1, y0 - 1, x1 + 1, y1 + 1], t + 2, OUTLINE);
    }
    for (r, d) in rects.iter().zip(&f.detections) {
        frame_rect(img, *r, t, Rgb(box_color(d.class_id)));
    }
    let banner_h = banner_height(st);
    for (r, d) in rects.iter().zip(&f.detections) {
        let text = format!("{} {:.2}", d.label, d.score);
        let tw = text_width(&fonts.bold, st.small, &text).ceil() as i64;
        let lh = (st.small * 1.25).ceil() as i64;
        let (lw, x0) = (tw + 2 * st.pad as i64, r[0] - 1);
        // Above the box, flush with its outline; inside it when that would touch the banner,
        // and never under the banner (a box may start behind it).
        let y0 = if r[1] - 1 - lh >= banner_h as i64 { r[1] - 1 - lh } else { (r[1] + t + 1).max(banner_h as i64) };
        let x0 = x0.min(w - lw).max(0);
        fill(img, x0, y0, x0 + lw, y0 + lh, Rgb(box_color(d.class_id)), 1.0);
        let ty = y0 as f32 + (lh as f32 - st.small * 1.16) / 2.0;
        draw_text(img, &fonts.bold, st.small, (x0 + st.pad as i64) as f32, ty, OUTLINE, &text);
    }
    draw_banner(img, fonts, st, banner);
    Drawn { banner_height: banner_h, rects }
}

fn banner_height(st: &Style) -> u32 {
    (st.pad * 3) + (st.text * 1.2).ceil() as u32 + (st.small * 1.2).ceil() as u32
}

fn draw_banner(img: &mut RgbImage, fonts: &Fonts, st: &Style, b: &BannerLines) {
    let w = img.width() as i64;
    let h = banner_height(st) as i64;
    let pad = st.pad as f32;
    fill(img, 0, 0, w, h, BG, 0.72);
    fill(img, 0, h - 2, w, h, b.status_color, 1.0);
    // Status tag on the right of the first line, title on its left.
    let tag_w = text_width(&fonts.bold, st.small, &b.status).ceil() + 2.0 * pad;
    let tag_h = (st.text * 1.2).ceil();
    let tag_x = w as f32 - tag_w - pad;
    fill(img, tag_x as i64, pad as i64, (tag_x + tag_w) as i64, (pad + tag_h) as i64, b.status_color, 1.0);
    draw_text(img, &fonts.bold, st.small, tag_x + pad, pad + (tag_h - st.small * 1.16) / 2.0, OUTLINE, &b.status);
    let title = fit(&fonts.bold, st.text, &b.title, tag_x - 2.0 * pad);
    draw_text(img, &fonts.bold, st.text, pad, pad, WHITE, &title);
    let detail = fit(&fonts.regular, st.small, &b.detail, w as f32 - 2.0 * pad);
    let y2 = pad * 2.0 + (st.text * 1.2).ceil();
    draw_text(img, &fonts.regular, st.small, pad, y2, Rgb([225, 228, 232]), &detail);
}

/// `text`, shortened with an ellipsis to fit `max` px.
fn fit(font: &FontRef, px: f32, text: &str, max: f32) -> String {
    if text_width(font, px, text) <= max {
        return text.to_string();
    }
    let mut s: String = text.to_string();
    while !s.is_empty() && text_width(font, px, &format!("{s}…")) > max {
        s.pop();
    }
    format!("{}…", s.trim_end())
}

// ---- the overview sheet ---------------------------------------------------------------

const TILE_W: u32 = 480;
const TILE_H: u32 = 360;
const MID_W: u32 = 380;
const HEADER_H: u32 = 46;
const GAP: u32 = 6;

/// The six annotated frames around a top view of the robot: front cameras on top, rear at the
/// bottom, left on the left; the middle column holds the robot and the timing.
fn overview(
    s: &Setup,
    imgs: &[RgbImage],
    frames: &[Frame],
    timing: &Timing,
    comparison: Option<&Comparison>,
    step: Option<(usize, usize)>,
) -> RgbImage {
    let width = 2 * TILE_W + MID_W + 4 * GAP;
    let height = HEADER_H + 3 * TILE_H + 4 * GAP;
    let mut sheet = RgbImage::from_pixel(width, height, BG);
    let fonts = &s.fonts;

    // Header.
    let title = match step {
        Some((k, n)) => format!("gated-ssd · six cameras · step {k} of {n}"),
        None => "gated-ssd · six cameras, one batch".to_string(),
    };
    draw_text(&mut sheet, &fonts.bold, 24.0, 14.0, 9.0, WHITE, &title);
    let right = format!("{} · boxes at score > {:.2}", gate_words(s), s.score);
    let rw = text_width(&fonts.regular, 16.0, &right);
    draw_text(&mut sheet, &fonts.regular, 16.0, width as f32 - rw - 14.0, 15.0, Rgb([200, 204, 210]), &right);

    // Tiles: (column, row) of each camera.
    let cells = [(0, 0), (2, 0), (0, 1), (2, 1), (0, 2), (2, 2)];
    let col_x = [GAP, GAP * 2 + TILE_W, GAP * 3 + TILE_W + MID_W];
    for (c, (img, f)) in imgs.iter().zip(frames).enumerate() {
        let (col, row) = cells[c];
        let (x, y) = (col_x[col], HEADER_H + GAP + row * (TILE_H + GAP));
        let sc = (TILE_W as f32 / img.width() as f32).min(TILE_H as f32 / img.height() as f32);
        let (tw, th) = (
            ((img.width() as f32 * sc).round() as u32).clamp(1, TILE_W),
            ((img.height() as f32 * sc).round() as u32).clamp(1, TILE_H),
        );
        let mut tile = image::imageops::resize(img, tw, th, image::imageops::FilterType::Triangle);
        let st = Style { text: 15.0, small: 12.0, line: 2, pad: 5 };
        let banner = banner_lines(s, c, f, None);
        annotate(&mut tile, fonts, &st, f, tw as f32 / img.width() as f32, &banner);
        let (ox, oy) = (x + (TILE_W - tw) / 2, y + (TILE_H - th) / 2);
        image::imageops::replace(&mut sheet, &tile, ox as i64, oy as i64);
    }

    // Middle column: robot top view (middle row), heading above, timing below.
    let mx = col_x[1] as f32;
    let cx = mx + MID_W as f32 / 2.0;
    let top = (HEADER_H + GAP) as f32;
    let grey = Rgb([150, 155, 162]);
    let arrow = "▲ heading";
    let aw = text_width(&fonts.bold, 18.0, arrow);
    draw_text(&mut sheet, &fonts.bold, 18.0, cx - aw / 2.0, top + TILE_H as f32 - 34.0, grey, arrow);
    let lines0 = [
        "Each frame: backbone + gate.".to_string(),
        "Only frames the gate passes run".to_string(),
        "SSD extras, heads and NMS.".to_string(),
    ];
    for (i, l) in lines0.iter().enumerate() {
        let lw = text_width(&fonts.regular, 16.0, l);
        draw_text(
            &mut sheet,
            &fonts.regular,
            16.0,
            cx - lw / 2.0,
            top + 40.0 + i as f32 * 24.0,
            Rgb([200, 204, 210]),
            l,
        );
    }
    let legend = [(DISPATCHED, "dispatched"), (SKIPPED, "skipped by a gate")];
    let mut lx = cx - 140.0;
    for (col, name) in legend {
        let y = top + 130.0;
        fill(&mut sheet, lx as i64, y as i64 + 3, lx as i64 + 14, y as i64 + 17, col, 1.0);
        draw_text(&mut sheet, &fonts.regular, 16.0, lx + 20.0, y, WHITE, name);
        lx += 20.0 + text_width(&fonts.regular, 16.0, name) + 30.0;
    }
    let info = s.det.info();
    let weights = s.weights.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
    for (i, l) in [format!("model: {} SSD300", info.arch), format!("weights: {weights}")].iter().enumerate() {
        let l = fit(&fonts.regular, 15.0, l, MID_W as f32 - 20.0);
        let lw = text_width(&fonts.regular, 15.0, &l);
        draw_text(&mut sheet, &fonts.regular, 15.0, cx - lw / 2.0, top + 185.0 + i as f32 * 22.0, grey, &l);
    }
    let cy = top + (TILE_H + GAP) as f32 + TILE_H as f32 / 2.0;
    robot(&mut sheet, fonts, cx, cy, frames, s.mode);

    let mut y = top + 2.0 * (TILE_H + GAP) as f32 + 14.0;
    // Draws a line of text in the middle column; returns its top.
    let mut line = |sheet: &mut RgbImage, font: &FontRef, px: f32, col: Rgb<u8>, text: &str| {
        let t = fit(font, px, text, MID_W as f32 - 20.0);
        draw_text(sheet, font, px, mx + 12.0, y, col, &t);
        y += px * 1.45;
        y - px * 1.45
    };
    let d = frames.iter().filter(|f| f.dispatched).count();
    line(&mut sheet, &fonts.bold, 18.0, WHITE, &format!("{d} of {} frames dispatched", frames.len()));
    match comparison {
        Some(c) => {
            let (o, g) = (c.default_ssd.total_ms, c.gated.total_ms);
            line(&mut sheet, &fonts.regular, 15.0, grey, &format!("batch time, median of {} runs:", c.runs));
            for (name, v, col) in [("default SSD", o, WHITE), ("gated", g, DISPATCHED)] {
                let y = line(&mut sheet, &fonts.bold, 17.0, col, name);
                let t = format!("{v:.1} ms");
                let tw = text_width(&fonts.bold, 17.0, &t);
                draw_text(&mut sheet, &fonts.bold, 17.0, mx + MID_W as f32 - 24.0 - tw, y, col, &t);
            }
            let (od, gd) = (c.default_range_ms, c.gated_range_ms);
            line(
                &mut sheet,
                &fonts.regular,
                15.0,
                grey,
                &format!("single runs {:.0}–{:.0} and {:.0}–{:.0} ms", od.0, od.1, gd.0, gd.1),
            );
            line(
                &mut sheet,
                &fonts.regular,
                15.0,
                WHITE,
                &format!("{:+.1}% batch time with the gate", 100.0 * (g / o - 1.0)),
            );
            if !c.gated.gpu_ms.is_empty() {
                let gpu: f64 = c.gated.gpu_ms.values().sum();
                let gpu_o: f64 = c.default_ssd.gpu_ms.values().sum();
                line(&mut sheet, &fonts.regular, 15.0, grey, &format!("GPU time: {gpu_o:.1} → {gpu:.1} ms"));
                let stage = |t: &Timing, k: &str| t.gpu_ms.get(k).copied();
                if let (Some(a), Some(b)) = (stage(&c.default_ssd, "extras+heads"), stage(&c.gated, "extras+heads")) {
                    let gate = stage(&c.gated, "gate").map_or(String::new(), |v| format!(", gate {v:.1}"));
                    line(
                        &mut sheet,
                        &fonts.regular,
                        15.0,
                        grey,
                        &format!("of which extras+heads {a:.1} → {b:.1}{gate}"),
                    );
                }
            }
        }
        None => {
            line(&mut sheet, &fonts.regular, 15.0, grey, "batch time (host wall clock):");
            line(&mut sheet, &fonts.bold, 17.0, DISPATCHED, &format!("gated  {:8.1} ms", timing.total_ms));
            line(
                &mut sheet,
                &fonts.regular,
                15.0,
                grey,
                &format!("backbone+gate {:.1}, heads {:.1} ms", timing.backbone_gate_ms, timing.heads_ms),
            );
        }
    }
    line(&mut sheet, &fonts.regular, 14.0, grey, &format!("on {}", s.adapter_short));
    sheet
}

/// The robot from above: a body, and per camera a wedge in its viewing direction coloured by
/// the gate's decision.
fn robot(img: &mut RgbImage, fonts: &Fonts, cx: f32, cy: f32, frames: &[Frame], mode: GateMode) {
    let body = 62.0f32;
    let reach = 150.0f32;
    for (c, (_, deg)) in CAMERAS.iter().enumerate() {
        let f = &frames[c];
        let col = match (mode, f.dispatched) {
            (GateMode::Gated, false) => SKIPPED,
            _ => DISPATCHED,
        };
        let a = deg.to_radians();
        // A 50-degree wedge from the body's edge outwards, in 5 px steps of radius.
        let mut r = body;
        while r < reach - 30.0 {
            let half = 25f32.to_radians();
            let steps = (r * 2.0 * half) as i32;
            for k in 0..=steps {
                let t = a - half + 2.0 * half * k as f32 / steps.max(1) as f32;
                let (x, y) = (cx + r * t.sin(), cy - r * t.cos());
                let alpha = 0.55 * (1.0 - (r - body) / (reach - body));
                fill(img, x as i64, y as i64, x as i64 + 2, y as i64 + 2, col, alpha);
            }
            r += 1.5;
        }
        let label = format!("{c}");
        let (lx, ly) = (cx + (reach - 14.0) * a.sin(), cy - (reach - 14.0) * a.cos());
        let lw = text_width(&fonts.bold, 16.0, &label);
        draw_text(img, &fonts.bold, 16.0, lx - lw / 2.0, ly - 10.0, WHITE, &label);
    }
    // Body.
    let r2 = body * body;
    let (x0, y0) = ((cx - body) as i64, (cy - body) as i64);
    for y in y0..=(cy + body) as i64 {
        for x in x0..=(cx + body) as i64 {
            let (dx, dy) = (x as f32 - cx, y as f32 - cy);
            let d2 = dx * dx + dy * dy;
            if d2 <= r2 {
                let col = if d2 >= (body - 3.0) * (body - 3.0) { Rgb([200, 204, 210]) } else { Rgb([60, 64, 72]) };
                fill(img, x, y, x + 1, y + 1, col, 1.0);
            }
        }
    }
    let t = "robot";
    let tw = text_width(&fonts.bold, 16.0, t);
    draw_text(img, &fonts.bold, 16.0, cx - tw / 2.0, cy - 10.0, WHITE, t);
}
