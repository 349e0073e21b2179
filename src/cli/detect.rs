//! `gated-ssd detect`: run the detector over image files; print a table, write JSON and/or the
//! raw head outputs. A file that cannot be read is reported by path; the others are processed.

use std::io::Write;
use std::path::{Path, PathBuf};

use gated_ssd::{Detector, DetectorOptions, Error, Frame, GateMode, GpuContext, PostprocessOptions};
use safetensors::tensor::{Dtype, TensorView};
use serde_json::json;

use super::progress;

const EXIT_STATUS: &str = "\
Exit status: 0 when every image was processed, 1 when some image failed, 2 on a usage,
weights or GPU error (after a GPU error, the results computed before it are still printed
and written, and the images not reached are listed as not processed).";

#[derive(clap::Args, Debug)]
#[command(after_help = EXIT_STATUS)]
pub struct DetectArgs {
    /// Image files (PNG, JPEG, ...).
    #[arg(value_name = "IMAGE", required_unless_present = "sequence")]
    pub images: Vec<PathBuf>,
    /// safetensors weights (default: found as `gated-ssd --help` describes)
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Dispatch frames whose person probability is above P (default: the weights'
    /// recommended value, else 0.5).
    #[arg(long, value_name = "P", conflicts_with = "no_gate")]
    pub gate_threshold: Option<f32>,
    /// Send every frame through extras and heads (the gate is still reported).
    #[arg(long)]
    pub no_gate: bool,
    /// With weights that have an early gate: frames at or below P there skip features.6..8 too
    /// (default: the weights' recommended value, else 0.5).
    #[arg(long, value_name = "P", conflicts_with_all = ["no_gate", "no_early_gate"])]
    pub early_gate_threshold: Option<f32>,
    /// Do not use the weights' early gate (the paper's gate alone).
    #[arg(long)]
    pub no_early_gate: bool,
    /// Minimum class score of a detection (default: the weights' recommended
    /// `score_threshold`, else torchvision's 0.01; evaluation passes 0.01).
    #[arg(long, value_name = "S")]
    pub score_threshold: Option<f32>,
    /// NMS IoU threshold.
    #[arg(long, value_name = "T", default_value_t = PostprocessOptions::default().nms_iou)]
    pub iou: f32,
    /// Detections kept per image.
    #[arg(long, value_name = "N", default_value_t = PostprocessOptions::default().max_detections)]
    pub max_detections: usize,
    /// Frames per GPU batch.
    #[arg(long, value_name = "N", default_value_t = DetectorOptions::default().max_batch)]
    pub max_batch: u32,
    /// Write results as JSON (`-` for stdout).
    #[arg(long, value_name = "OUT")]
    pub json: Option<String>,
    /// Write gate logits, dispatched frame indices and raw head outputs (loc, conf) as
    /// safetensors.
    #[arg(long, value_name = "OUT")]
    pub raw: Option<PathBuf>,
    /// Store feature maps as f16 (where the adapter has shader-f16).
    #[arg(long)]
    pub f16: bool,
    /// No table on stdout.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub memory: super::sequence::MemoryArgs,
}

struct Outcome {
    path: PathBuf,
    result: Result<Frame, Error>,
}

/// The score threshold in use and where it came from (reported on stderr and in the JSON).
pub(super) struct Score {
    value: f32,
    source: &'static str,
}

/// Everything one run collects, image by image.
#[derive(Default)]
struct Collected {
    outcomes: Vec<Outcome>,
    gate_logits: Vec<f32>,
    raw: Vec<(usize, Vec<f32>, Vec<f32>)>,
    /// The GPU error that stopped the run, if one did.
    fatal: Option<String>,
}

pub fn run(a: &DetectArgs) -> Result<i32, String> {
    a.memory.check_unused()?;
    if let Some(dir) = &a.memory.sequence {
        return super::sequence::run(a, dir);
    }
    let weights = super::weights_path(a.weights.as_deref())?;
    let (det, score) = load(a, &weights)?;
    let total = a.images.len();
    let c = process(&det, &a.images, a.raw.is_some());
    let failed = c.outcomes.iter().filter(|o| o.result.is_err()).count();
    if !a.quiet && a.json.as_deref() != Some("-") {
        print_table(&c.outcomes, &det, &score);
    }
    if let Some(out) = &a.json {
        write_json(out, &c.outcomes, &det, &score).map_err(|e| format!("--json {out}: {e}"))?;
    }
    if let Some(out) = &a.raw {
        write_raw(out, &c.gate_logits, &c.raw, det.num_anchors(), det.classes().len())
            .map_err(|e| format!("--raw {}: {e}", out.display()))?;
    }
    if let Some(why) = c.fatal {
        return Err(format!("{} of {total} images processed before a GPU error: {why}", total - failed));
    }
    if failed > 0 {
        eprintln!("{failed} of {total} images failed");
        return Ok(1);
    }
    Ok(0)
}

/// The detector with the options asked for, and the score threshold it uses.
pub(super) fn load(a: &DetectArgs, weights: &Path) -> Result<(Detector, Score), String> {
    let mut opts = DetectorOptions {
        gate_threshold: a.gate_threshold,
        early_gate: !a.no_early_gate,
        early_gate_threshold: a.early_gate_threshold,
        max_batch: a.max_batch,
        ..Default::default()
    };
    if a.no_gate {
        opts.gate = GateMode::Ungated;
    }
    opts.postprocess.nms_iou = a.iou;
    opts.postprocess.max_detections = a.max_detections;
    if let Some(s) = a.score_threshold {
        opts.postprocess.score_threshold = s;
    }
    if a.f16 {
        opts.f16_storage = Some(true);
    }
    let ctx = GpuContext::new().map_err(|e| e.to_string())?;
    let mut det = Detector::from_path(ctx, weights, opts).map_err(|e| e.to_string())?;
    for note in &det.info().notes {
        eprintln!("note: {}: {note}", weights.display());
    }
    let score = match (a.score_threshold, det.info().score_threshold) {
        (Some(value), _) => Score { value, source: "--score-threshold" },
        (None, Some(value)) => Score { value, source: "the weights' recommended score" },
        (None, None) => Score {
            value: PostprocessOptions::default().score_threshold,
            source: "torchvision's default; the weights recommend none",
        },
    };
    det.set_score_threshold(score.value).map_err(|e| format!("{}: {e}", weights.display()))?;
    if a.score_threshold.is_none() {
        eprintln!("score threshold {} ({}; --score-threshold S to change)", score.value, score.source);
    }
    Ok((det, score))
}

/// Run every image, one batch at a time so memory stays bounded however many files are given.
/// A GPU failure (device lost, out of memory) stops the run, but what was computed before it
/// is kept; the images it did not reach are reported as such.
fn process(det: &Detector, paths: &[PathBuf], want_raw: bool) -> Collected {
    let batch = det.max_batch().max(1) as usize;
    let bar =
        if paths.len() > batch { progress::bar(paths.len() as u64, "images") } else { progress::ProgressBar::hidden() };
    let mut c = Collected::default();
    for chunk in paths.chunks(batch) {
        match &c.fatal {
            Some(why) => {
                for p in chunk {
                    c.outcomes.push(Outcome { path: p.clone(), result: Err(not_processed(p, why)) });
                    c.gate_logits.extend([f32::NAN; 2]);
                }
            }
            None => run_batch(det, chunk, want_raw, &bar, &mut c),
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    c
}

/// Decode and detect one batch, appending its outcomes to `c`.
fn run_batch(det: &Detector, chunk: &[PathBuf], want_raw: bool, bar: &progress::ProgressBar, c: &mut Collected) {
    let decoded: Vec<Result<image::DynamicImage, Error>> =
        chunk.iter().map(|p| gated_ssd::image_file::open(p)).collect();
    let good: Vec<&image::DynamicImage> = decoded.iter().filter_map(|r| r.as_ref().ok()).collect();
    let (mut frames, report_raw) = match det.run(&good, want_raw) {
        Ok(report) => (report.frames.into_iter(), report.raw),
        Err(e) => {
            bar.suspend(|| eprintln!("error: {e}"));
            c.fatal = Some(e.to_string());
            (Vec::new().into_iter(), Vec::new())
        }
    };
    let mut good_index = Vec::new();
    for (p, r) in chunk.iter().zip(decoded) {
        let i = c.outcomes.len();
        let result = match (r, &c.fatal) {
            (Err(e), _) => Err(e),
            (Ok(_), Some(why)) => Err(not_processed(p, why)),
            (Ok(_), None) => {
                good_index.push(i);
                frames.next().unwrap_or_else(|| {
                    let reason = "internal: the detector returned fewer frames".into();
                    Err(Error::ImageFile { path: p.clone(), reason })
                })
            }
        };
        c.gate_logits.extend(result.as_ref().ok().and_then(|f| f.gate_logits).unwrap_or([f32::NAN; 2]));
        if let (Err(e), None) = (&result, &c.fatal) {
            bar.suspend(|| eprintln!("error: {e}"));
        }
        c.outcomes.push(Outcome { path: p.clone(), result });
    }
    for r in report_raw {
        c.raw.push((good_index[r.frame], r.loc, r.conf));
    }
}

/// An image the run did not reach because of an earlier GPU error `why`.
fn not_processed(path: &Path, why: &str) -> Error {
    Error::ImageFile { path: path.to_path_buf(), reason: format!("not processed: {why}") }
}

fn print_table(outcomes: &[Outcome], det: &Detector, score: &Score) {
    let early = if det.has_early_gate() {
        format!("early gate threshold {:.3}, ", det.early_gate_threshold())
    } else {
        String::new()
    };
    let gate = match det.options().gate {
        GateMode::Gated => format!("{early}gate threshold {:.3}", det.gate_threshold()),
        _ => "gate off: every frame dispatched".into(),
    };
    println!("{gate}; score threshold {} ({})", score.value, score.source);
    for o in outcomes {
        match &o.result {
            Err(e) => println!("{}: ERROR {e}", o.path.display()),
            Ok(f) => {
                let mut p = f.gate_prob.map_or("-".into(), |p| format!("{p:.3}"));
                if let Some(e) = f.early_gate_prob {
                    p = format!("{p} (early {e:.3})");
                }
                let state = if f.dispatched { "dispatched" } else { "skipped" };
                println!(
                    "{} ({}x{}): p(person) {p}, {state}, {} detections",
                    o.path.display(),
                    f.width,
                    f.height,
                    f.detections.len()
                );
                for d in f.detections.iter().take(10) {
                    println!(
                        "    {:<12} {:.3}  [{:.1}, {:.1}, {:.1}, {:.1}]",
                        d.label, d.score, d.bbox[0], d.bbox[1], d.bbox[2], d.bbox[3]
                    );
                }
                if f.detections.len() > 10 {
                    println!("    ... {} more", f.detections.len() - 10);
                }
            }
        }
    }
}

/// JSON numbers must be finite: NaN/inf become null.
fn num(v: f32) -> serde_json::Value {
    if v.is_finite() {
        json!(v)
    } else {
        serde_json::Value::Null
    }
}

/// `{"score_threshold", "score_threshold_source", "gate_threshold", "early_gate_threshold",
/// "images": [...]}`; the thresholds are null when the gate is off (the early one also without
/// an early gate).
fn write_json(out: &str, outcomes: &[Outcome], det: &Detector, score: &Score) -> std::io::Result<()> {
    let images: Vec<serde_json::Value> = outcomes
        .iter()
        .map(|o| match &o.result {
            Ok(f) => json!({
                "path": o.path.display().to_string(),
                "width": f.width,
                "height": f.height,
                "gate_prob": f.gate_prob.map(num),
                "early_gate_prob": f.early_gate_prob.map(num),
                "dispatched": f.dispatched,
                "detections": f.detections.iter().map(|d| json!({
                    "box": d.bbox.iter().map(|v| num(*v)).collect::<Vec<_>>(),
                    "score": num(d.score),
                    "label": d.label,
                    "class_id": d.class_id,
                })).collect::<Vec<_>>(),
            }),
            Err(e) => json!({
                "path": o.path.display().to_string(),
                "error": e.to_string(),
                "gate_prob": null,
                "dispatched": false,
                "detections": [],
            }),
        })
        .collect();
    let gated = det.options().gate == GateMode::Gated;
    let gate = gated.then(|| num(det.gate_threshold()));
    let early = (gated && det.has_early_gate()).then(|| num(det.early_gate_threshold()));
    let doc = json!({
        "score_threshold": num(score.value),
        "score_threshold_source": score.source,
        "gate_threshold": gate,
        "early_gate_threshold": early,
        "images": images,
    });
    let text = serde_json::to_string_pretty(&doc)?;
    if out == "-" {
        let mut s = std::io::stdout().lock();
        s.write_all(text.as_bytes())?;
        s.write_all(b"\n")
    } else {
        std::fs::write(out, text + "\n")
    }
}

fn view(d: Dtype, s: Vec<usize>, data: &[u8]) -> Result<TensorView<'_>, String> {
    TensorView::new(d, s, data).map_err(|e| e.to_string())
}

/// `gate_logits` [N, 2] (NaN rows for images that failed), `frame_index` I64 [K], `loc`
/// [K, anchors, 4], `conf` [K, anchors, C].
fn write_raw(
    out: &Path,
    gate: &[f32],
    raw: &[(usize, Vec<f32>, Vec<f32>)],
    anchors: usize,
    classes: usize,
) -> Result<(), String> {
    let n = gate.len() / 2;
    let k = raw.len();
    let idx: Vec<i64> = raw.iter().map(|r| r.0 as i64).collect();
    let loc: Vec<f32> = raw.iter().flat_map(|r| r.1.iter().copied()).collect();
    let conf: Vec<f32> = raw.iter().flat_map(|r| r.2.iter().copied()).collect();
    let b = |v: &[f32]| bytemuck::cast_slice::<f32, u8>(v).to_vec();
    let (gb, ib, lb, cb) = (b(gate), bytemuck::cast_slice::<i64, u8>(&idx).to_vec(), b(&loc), b(&conf));
    let tensors = vec![
        ("gate_logits".to_string(), view(Dtype::F32, vec![n, 2], &gb)?),
        ("frame_index".to_string(), view(Dtype::I64, vec![k], &ib)?),
        ("loc".to_string(), view(Dtype::F32, vec![k, anchors, 4], &lb)?),
        ("conf".to_string(), view(Dtype::F32, vec![k, anchors, classes], &cb)?),
    ];
    safetensors::serialize_to_file(tensors, None, out).map_err(|e| e.to_string())
}
