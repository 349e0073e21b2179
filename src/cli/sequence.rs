//! `gated-ssd detect --sequence DIR`: synchronized camera folders (`DIR/<camera>/`, frames in
//! name order) through [`gated_ssd::Cameras`], one step per frame index; per frame its decision
//! and reason (gate, hold, watchdog, skipped) as a table line or a JSON line.

use std::io::Write;
use std::path::{Path, PathBuf};

use gated_ssd::{CameraPolicy, Cameras, Error};
use serde_json::json;

use super::detect::{load, DetectArgs};

/// The memory options of `detect --sequence`.
#[derive(clap::Args, Debug)]
pub struct MemoryArgs {
    /// Folder of camera folders (`DIR/cam0/`, `DIR/cam1/`, ...; any names, in name order):
    /// frame k of every camera is one step, with per-camera memory (hold and watchdog).
    #[arg(long, value_name = "DIR", conflicts_with = "images")]
    pub sequence: Option<PathBuf>,
    /// With --sequence: frames a camera stays dispatched after a detection scoring 0.5 or more, or a gate
    /// probability above --hold-gate [default: 2].
    #[arg(long, value_name = "N")]
    pub hold: Option<u32>,
    /// With --sequence: gate probability above which a frame starts the hold [default: 0.7, or the
    /// gate threshold where that is higher].
    #[arg(long, value_name = "P")]
    pub hold_gate: Option<f32>,
    /// With --sequence: most frames in a row a camera is skipped [default: 2].
    #[arg(long, value_name = "N")]
    pub max_skip: Option<u32>,
    /// With --sequence: judge every frame alone (the paper's gate: no hold, no watchdog).
    #[arg(long, conflicts_with_all = ["hold", "hold_gate", "max_skip"])]
    pub no_memory: bool,
}

impl MemoryArgs {
    /// The options given without --sequence, which would do nothing: a usage error. (clap's
    /// `requires` cannot say it: --sequence conflicts with the image list, which satisfies it.)
    pub fn check_unused(&self) -> Result<(), String> {
        let given = [self.hold.is_some(), self.hold_gate.is_some(), self.max_skip.is_some(), self.no_memory];
        if self.sequence.is_none() && given.contains(&true) {
            return Err("--hold, --hold-gate, --max-skip and --no-memory need --sequence DIR".into());
        }
        Ok(())
    }

    /// The camera policy these options ask for under `gate_threshold`: the default hold gate
    /// follows a threshold raised above it (a hold gate below the threshold is refused).
    fn policy(&self, gate_threshold: f32) -> CameraPolicy {
        if self.no_memory {
            return CameraPolicy::off();
        }
        let d = CameraPolicy::default();
        CameraPolicy {
            hold: self.hold.unwrap_or(d.hold),
            hold_gate: self.hold_gate.unwrap_or(d.hold_gate.max(gate_threshold)),
            max_skip: self.max_skip.or(d.max_skip),
            ..d
        }
    }
}

/// The camera folders of `dir` and each one's frames.
fn cameras(dir: &Path) -> Result<Vec<(String, Vec<PathBuf>)>, String> {
    let list = |d: &Path| -> Result<Vec<PathBuf>, String> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(d)
            .map_err(|e| format!("--sequence {}: {e}", d.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        v.sort();
        Ok(v)
    };
    let mut cams = Vec::new();
    for d in list(dir)?.into_iter().filter(|p| p.is_dir()) {
        let name = d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        cams.push((name, list(&d)?.into_iter().filter(|p| p.is_file()).collect()));
    }
    if cams.is_empty() {
        return Err(format!("--sequence {}: no camera folders in it", dir.display()));
    }
    Ok(cams)
}

pub fn run(a: &DetectArgs, dir: &Path) -> Result<i32, String> {
    let cams = cameras(dir)?;
    let weights = super::weights_path(a.weights.as_deref())?;
    let (det, _score) = load(a, &weights)?;
    let policy = a.memory.policy(det.gate_threshold());
    let mut stream = Cameras::new(&det, cams.len(), policy).map_err(|e| e.to_string())?;
    let mut out: Box<dyn Write> = match a.json.as_deref() {
        None | Some("-") => Box::new(std::io::stdout().lock()),
        Some(path) => Box::new(std::fs::File::create(path).map_err(|e| format!("--json {path}: {e}"))?),
    };
    let steps = cams.iter().map(|c| c.1.len()).max().unwrap_or(0);
    let mut failed = 0;
    for k in 0..steps {
        let tags: Vec<usize> = (0..cams.len()).filter(|&c| k < cams[c].1.len()).collect();
        let (mut good, mut imgs) = (Vec::new(), Vec::new());
        for &c in &tags {
            match gated_ssd::image_file::open(&cams[c].1[k]) {
                Ok(img) => {
                    good.push(c);
                    imgs.push(img);
                }
                Err(e) => {
                    failed += 1;
                    report(&mut out, a, k, &cams[c], k, Err(&e)).map_err(|e| e.to_string())?;
                }
            }
        }
        let r = stream.step(&good, &imgs).map_err(|e| format!("step {k}: {e}"))?;
        for (&c, f) in good.iter().zip(&r.frames) {
            failed += f.is_err() as usize;
            report(&mut out, a, k, &cams[c], k, f.as_ref()).map_err(|e| e.to_string())?;
        }
    }
    Ok(if failed > 0 { 1 } else { 0 })
}

/// One frame's line: JSON with `--json`, else a table line.
fn report(
    out: &mut dyn Write,
    a: &DetectArgs,
    step: usize,
    (camera, frames): &(String, Vec<PathBuf>),
    k: usize,
    f: Result<&gated_ssd::CameraFrame, &Error>,
) -> std::io::Result<()> {
    let path = frames[k].display().to_string();
    if a.json.is_some() {
        let v = match f {
            Ok(f) => json!({
                "step": step, "camera": camera, "path": path, "gate_prob": f.gate_prob,
                "reason": f.reason.name(), "dispatched": f.frame.dispatched,
                "detections": f.frame.detections.iter().map(|d| json!({
                    "box": d.bbox, "score": d.score, "label": d.label,
                })).collect::<Vec<_>>(),
            }),
            Err(e) => json!({ "step": step, "camera": camera, "path": path, "error": e.to_string() }),
        };
        return writeln!(out, "{v}");
    }
    if a.quiet {
        return Ok(());
    }
    match f {
        Ok(f) => {
            let p = f.gate_prob.map_or("-".into(), |p| format!("{p:.3}"));
            let best = f.frame.detections.iter().map(|d| d.score).reduce(f32::max);
            let best = best.map_or("-".into(), |s| format!("{s:.2}"));
            let n = f.frame.detections.len();
            writeln!(out, "{step:>5} {camera:<10} p {p} {:<9} {n:>3} detections (best {best})  {path}", f.reason.name())
        }
        Err(e) => writeln!(out, "{step:>5} {camera:<10} ERROR {e}"),
    }
}
