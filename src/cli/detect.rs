//! `gated-ssd detect`: run the detector over image files; print a table, write JSON and/or the
//! raw head outputs. A file that cannot be read is reported by path; the others are processed.

use std::io::Write;
use std::path::{Path, PathBuf};

use gated_ssd::{Detector, DetectorOptions, Error, Frame, GateMode, GpuContext};
use safetensors::tensor::{Dtype, TensorView};
use serde_json::json;

use super::args::Args;

pub const USAGE: &str = "\
gated-ssd detect [--weights FILE] [--gate-threshold P | --no-gate] [--score-threshold S]
                 [--iou T] [--max-detections N] [--max-batch N] [--json OUT] [--raw OUT]
                 [--f16] [--quiet] IMAGE...

  --weights FILE       safetensors weights (default: weights/person.safetensors)
  --gate-threshold P   dispatch frames whose person probability is above P
                       (default: the weights' recommended value, else 0.5)
  --no-gate            send every frame through extras and heads (gate still reported)
  --score-threshold S  minimum class score of a detection (default 0.01)
  --iou T              NMS IoU threshold (default 0.45)
  --max-detections N   detections kept per image (default 200)
  --max-batch N        frames per GPU batch (default 6)
  --json OUT           write results as JSON (`-` for stdout)
  --raw OUT            write gate logits, dispatched frame indices and raw head outputs
                       (loc, conf) as safetensors
  --f16                store feature maps as f16 (where the adapter has shader-f16)
  --quiet              no table on stdout

Exit status: 0 when every image was processed, 1 when some image failed, 2 on a usage,
weights or GPU error (after a GPU error, the results computed before it are still printed
and written, and the images not reached are listed as not processed).";

struct Outcome {
    path: PathBuf,
    result: Result<Frame, Error>,
}

pub fn run(argv: &[String]) -> Result<i32, String> {
    let a = Args::parse(
        argv,
        &["weights", "gate-threshold", "score-threshold", "iou", "max-detections", "max-batch", "json", "raw"],
        &["no-gate", "f16", "quiet", "help"],
    )?;
    if a.flag("help") {
        println!("{USAGE}");
        return Ok(0);
    }
    if a.positional.is_empty() {
        return Err("no images given".into());
    }
    if a.flag("no-gate") && a.value("gate-threshold").is_some() {
        return Err("--no-gate and --gate-threshold exclude each other".into());
    }
    let mut opts = DetectorOptions { gate_threshold: a.parsed("gate-threshold")?, ..Default::default() };
    if a.flag("no-gate") {
        opts.gate = GateMode::Ungated;
    }
    if let Some(s) = a.parsed("score-threshold")? {
        opts.postprocess.score_threshold = s;
    }
    if let Some(t) = a.parsed("iou")? {
        opts.postprocess.nms_iou = t;
    }
    if let Some(n) = a.parsed("max-detections")? {
        opts.postprocess.max_detections = n;
    }
    if let Some(n) = a.parsed("max-batch")? {
        opts.max_batch = n;
    }
    if a.flag("f16") {
        opts.f16_storage = Some(true);
    }
    let weights = a.value("weights").map(PathBuf::from).unwrap_or_else(super::default_weights);
    let ctx = GpuContext::new().map_err(|e| e.to_string())?;
    let det = Detector::from_path(ctx.clone(), &weights, opts).map_err(|e| e.to_string())?;
    for note in &det.info().notes {
        eprintln!("note: {}: {note}", weights.display());
    }
    let want_raw = a.value("raw").is_some();
    let paths: Vec<PathBuf> = a.positional.iter().map(PathBuf::from).collect();
    let total = paths.len();
    let show_progress = total > det.max_batch() as usize;
    let mut outcomes: Vec<Outcome> = Vec::with_capacity(total);
    let mut gate_logits: Vec<f32> = Vec::with_capacity(total * 2);
    let mut raw: Vec<(usize, Vec<f32>, Vec<f32>)> = Vec::new();
    // Decode one batch at a time so memory stays bounded however many files are given.
    // A GPU failure (device lost, out of memory) stops the run, but what was computed before
    // it is still printed and written; the images it did not reach are reported as such.
    let mut fatal: Option<String> = None;
    for chunk in paths.chunks(det.max_batch() as usize) {
        let base = outcomes.len();
        if let Some(why) = &fatal {
            for p in chunk {
                outcomes.push(Outcome { path: p.clone(), result: Err(not_processed(p, why)) });
                gate_logits.extend([f32::NAN; 2]);
            }
            continue;
        }
        let decoded: Vec<(usize, Result<image::DynamicImage, Error>)> =
            chunk.iter().enumerate().map(|(i, p)| (base + i, gated_ssd::image_file::open(p))).collect();
        let good: Vec<&image::DynamicImage> = decoded.iter().filter_map(|(_, r)| r.as_ref().ok()).collect();
        let (mut frames, report_raw) = match det.run(&good, want_raw) {
            Ok(report) => (report.frames.into_iter(), report.raw),
            Err(e) => {
                eprintln!("error: {e}");
                fatal = Some(e.to_string());
                (Vec::new().into_iter(), Vec::new())
            }
        };
        let mut good_index = Vec::new();
        for (i, r) in decoded {
            let result = match (r, &fatal) {
                (Err(e), _) => Err(e),
                (Ok(_), Some(why)) => Err(not_processed(&paths[i], why)),
                (Ok(_), None) => {
                    good_index.push(i);
                    frames.next().unwrap_or_else(|| {
                        let reason = "internal: the detector returned fewer frames".into();
                        Err(Error::ImageFile { path: paths[i].clone(), reason })
                    })
                }
            };
            let logits = result.as_ref().ok().and_then(|f| f.gate_logits).unwrap_or([f32::NAN; 2]);
            gate_logits.extend(logits);
            if fatal.is_none() {
                if let Err(e) = &result {
                    eprintln!("error: {e}");
                }
            }
            outcomes.push(Outcome { path: paths[i].clone(), result });
        }
        for r in report_raw {
            raw.push((good_index[r.frame], r.loc, r.conf));
        }
        if show_progress {
            eprintln!("processed {}/{total} images", outcomes.len());
        }
    }
    let failed = outcomes.iter().filter(|o| o.result.is_err()).count();
    if !a.flag("quiet") && a.value("json") != Some("-") {
        print_table(&outcomes, det.gate_threshold(), det.options().gate);
    }
    if let Some(out) = a.value("json") {
        write_json(out, &outcomes).map_err(|e| format!("--json {out}: {e}"))?;
    }
    if let Some(out) = a.value("raw") {
        write_raw(Path::new(out), &gate_logits, &raw, det.num_anchors(), det.classes().len())
            .map_err(|e| format!("--raw {out}: {e}"))?;
    }
    if let Some(why) = fatal {
        return Err(format!("{} of {total} images processed before a GPU error: {why}", total - failed));
    }
    if failed > 0 {
        eprintln!("{failed} of {total} images failed");
        return Ok(1);
    }
    Ok(0)
}

/// An image the run did not reach because of an earlier GPU error `why`.
fn not_processed(path: &Path, why: &str) -> Error {
    Error::ImageFile { path: path.to_path_buf(), reason: format!("not processed: {why}") }
}

fn print_table(outcomes: &[Outcome], threshold: f32, mode: GateMode) {
    let gate = match mode {
        GateMode::Gated => format!("gate threshold {threshold:.3}"),
        _ => "gate off: every frame dispatched".into(),
    };
    println!("{gate}");
    for o in outcomes {
        match &o.result {
            Err(e) => println!("{}: ERROR {e}", o.path.display()),
            Ok(f) => {
                let p = f.gate_prob.map_or("-".into(), |p| format!("{p:.3}"));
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

fn write_json(out: &str, outcomes: &[Outcome]) -> std::io::Result<()> {
    let images: Vec<serde_json::Value> = outcomes
        .iter()
        .map(|o| match &o.result {
            Ok(f) => json!({
                "path": o.path.display().to_string(),
                "width": f.width,
                "height": f.height,
                "gate_prob": f.gate_prob.map(num),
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
    let text = serde_json::to_string_pretty(&json!({ "images": images }))?;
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
