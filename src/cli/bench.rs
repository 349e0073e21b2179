//! `gated-ssd bench`: the paper's Table I on this machine's adapter. For k = 0..6 of six
//! frames with people, batches of six real frames (k positives, 6-k empty scenes, positions
//! rotating over the cameras), default SSD (no gate) vs gated SSD, measured interleaved in the
//! same run. Two clocks: GPU time from timestamp queries (what the paper timed) and wall time
//! per batch on the host (upload, gate readback and post-processing included), plus per-stage
//! figures and achieved GFLOP/s against the adapter's measured FMA peak.

use std::path::{Path, PathBuf};

use gated_ssd::{Detector, DetectorOptions, GateMode, GpuContext, RunOptions, Timing};
use image::DynamicImage;
use serde_json::{json, Value};

use super::progress;

/// Profiles of every launch behind `--per-op` (the median is reported).
const PER_OP_REPS: usize = 5;

/// The paper's Table I (ms): (k, default mean, min, max, sd, gated mean, min, max, sd).
pub const PAPER_1070: [(u32, [f64; 8]); 7] = [
    (0, [49.80, 49.58, 50.66, 0.25, 38.5, 38.19, 39.65, 0.31]),
    (1, [49.80, 49.58, 50.66, 0.25, 40.72, 40.17, 41.35, 0.22]),
    (2, [49.80, 49.58, 50.66, 0.25, 42.61, 42.34, 43.62, 0.30]),
    (3, [49.80, 49.58, 50.66, 0.25, 44.40, 44.14, 45.15, 0.24]),
    (4, [49.80, 49.58, 50.66, 0.25, 46.24, 45.89, 46.92, 0.23]),
    (5, [49.80, 49.58, 50.66, 0.25, 48.21, 47.87, 49.11, 0.32]),
    (6, [49.80, 49.58, 50.66, 0.25, 50.82, 50.56, 51.91, 0.26]),
];
pub const PAPER_XAVIER: [(u32, [f64; 8]); 7] = [
    (0, [167.76, 164.48, 193.30, 4.45, 127.11, 125.48, 135.67, 2.65]),
    (1, [167.76, 164.48, 193.30, 4.45, 134.41, 131.96, 148.32, 2.73]),
    (2, [167.76, 164.48, 193.30, 4.45, 142.83, 140.30, 158.59, 3.31]),
    (3, [167.76, 164.48, 193.30, 4.45, 150.30, 146.49, 168.36, 4.37]),
    (4, [167.76, 164.48, 193.30, 4.45, 156.94, 153.91, 181.71, 4.35]),
    (5, [167.76, 164.48, 193.30, 4.45, 163.07, 158.98, 201.62, 6.41]),
    (6, [167.76, 164.48, 193.30, 4.45, 178.56, 172.97, 209.47, 5.29]),
];

/// mean / min / max / sample SD / median of a series.
#[derive(Debug, Clone, Copy, Default)]
pub struct Stats {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    pub sd: f64,
    pub median: f64,
}

impl Stats {
    pub fn of(v: &[f64]) -> Option<Stats> {
        if v.is_empty() {
            return None;
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = if v.len() > 1 { v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let median = if s.len() % 2 == 1 { s[s.len() / 2] } else { 0.5 * (s[s.len() / 2 - 1] + s[s.len() / 2]) };
        Some(Stats { mean, min: s[0], max: s[s.len() - 1], sd: var.sqrt(), median })
    }

    pub fn json(&self) -> Value {
        json!({"mean": self.mean, "min": self.min, "max": self.max, "sd": self.sd, "median": self.median})
    }
}

/// What one mode of one case recorded, batch by batch.
#[derive(Default)]
pub struct Series {
    pub wall: Vec<f64>,
    pub gpu: Vec<f64>,
    pub stages: std::collections::BTreeMap<&'static str, Vec<f64>>,
}

impl Series {
    fn push(&mut self, t: &Timing) {
        self.wall.push(t.total_ms);
        if !t.gpu_ms.is_empty() {
            self.gpu.push(t.gpu_ms.values().sum());
        }
        for (k, v) in [
            ("host.prepare", t.prepare_ms),
            ("host.backbone_gate_until_readback", t.backbone_gate_ms),
            ("host.decide", t.decide_ms),
            ("host.heads_until_readback", t.heads_ms),
            ("host.decode_nms", t.postprocess_ms),
        ] {
            self.stages.entry(k).or_default().push(v);
        }
        for (k, v) in &t.gpu_ms {
            let key: &'static str = match *k {
                "preprocess" => "gpu.preprocess",
                "backbone" => "gpu.backbone",
                "gate" => "gpu.gate",
                "early gate" => "gpu.early_gate",
                "features.6-8" => "gpu.features.6-8",
                _ => "gpu.extras+heads",
            };
            self.stages.entry(key).or_default().push(*v);
        }
    }

    pub fn json(&self) -> Value {
        let stages: serde_json::Map<String, Value> = self
            .stages
            .iter()
            .filter_map(|(k, v)| Stats::of(v).map(|s| (k.to_string(), json!({"median": s.median, "mean": s.mean}))))
            .collect();
        json!({
            "wall_ms": Stats::of(&self.wall).map(|s| s.json()),
            "gpu_ms": Stats::of(&self.gpu).map(|s| s.json()),
            "stages_ms": stages,
        })
    }

    /// The batch times the table reports: GPU time when measured, else wall time.
    pub fn reported(&self) -> &[f64] {
        if self.gpu.is_empty() {
            &self.wall
        } else {
            &self.gpu
        }
    }

    /// Statistics of [`Series::reported`].
    pub fn main(&self) -> Option<Stats> {
        Stats::of(self.reported())
    }
}

fn load_pool(dir: &Path) -> Result<Vec<(PathBuf, DynamicImage)>, String> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("--frames {}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            matches!(
                p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref(),
                Some("jpg" | "jpeg" | "png")
            )
        })
        .collect();
    paths.sort();
    paths.into_iter().map(|p| gated_ssd::image_file::open(&p).map(|i| (p, i)).map_err(|e| e.to_string())).collect()
}

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// safetensors weights (default: found as `gated-ssd --help` describes)
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Pool of real frames; each is classified by the real gate into person / empty
    /// (default: the demo frames, found like the weights: beside the executable as frames/ or
    /// ../share/gated-ssd/frames, else examples/six_cam/frames in the checkout).
    #[arg(long, value_name = "DIR")]
    pub frames: Option<PathBuf>,
    /// Batches of six per case (50: the paper's 300 images).
    #[arg(long, value_name = "N", default_value_t = 50, value_parser = clap::value_parser!(u32).range(1..))]
    pub runs: u32,
    /// Untimed batches before each case.
    #[arg(long, value_name = "N", default_value_t = 2)]
    pub warmup: u32,
    /// Values of k (frames with people, of six) to run.
    #[arg(long, value_name = "K,K,..", value_delimiter = ',', default_value = "0,1,2,3,4,5,6",
          value_parser = clap::value_parser!(u32).range(0..=6))]
    pub cases: Vec<u32>,
    /// Machine-readable results.
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
    /// Where table.md and the plot go.
    #[arg(long, value_name = "DIR", default_value = "out/bench")]
    pub out: PathBuf,
    /// Synthetic use: the gate is run but its decision is forced (positives are the frames
    /// marked as such by position); labelled as forced in the output.
    #[arg(long)]
    pub forced: bool,
    /// Skip the FMA peak measurement.
    #[arg(long)]
    pub no_peak: bool,
    /// Also time every kernel launch on its own (one batch of six, median of 5) and list them
    /// by time, with achieved GFLOP/s.
    #[arg(long)]
    pub per_op: bool,
    /// Store feature maps as f16 (where the adapter has shader-f16).
    #[arg(long)]
    pub f16: bool,
    /// Also run each case's batches through `Detector::stream` (two batches in flight),
    /// default SSD and GPU-driven gate, and report throughput (frames/s) and median latency
    /// per batch next to the same figures batch by batch.
    #[arg(long)]
    pub stream: bool,
}

/// One case: k of six frames with people, the three modes' series.
pub struct Case {
    pub k: u32,
    pub default: Series,
    pub gated: Series,
    pub gated_gpu: Series,
    /// The cascade (early gate, then the gate), when the weights have an early gate.
    pub cascade: Series,
    /// Frames the cascade dispatched over the measured batches (k per batch expected).
    pub cascade_dispatched: usize,
    /// With `--stream`: (default SSD, GPU-driven gate) through `Detector::stream`.
    pub stream: Option<(Streamed, Streamed)>,
}

/// One mode's batches through `Detector::stream`: the stream's wall time and each batch's
/// latency (taken from the input until its report is delivered).
#[derive(Debug, Clone, Default)]
pub struct Streamed {
    pub frames: usize,
    pub wall_ms: f64,
    pub latency: Vec<f64>,
}

impl Streamed {
    pub fn fps(&self) -> f64 {
        self.frames as f64 / (self.wall_ms * 1e-3)
    }

    pub fn json(&self) -> Value {
        json!({"frames_per_s": self.fps(), "latency_ms": Stats::of(&self.latency).map(|s| s.json())})
    }
}

/// Frames per second of a series run batch by batch (six frames a batch, wall time).
pub fn batch_fps(s: &Series) -> f64 {
    6.0 * s.wall.len() as f64 / (s.wall.iter().sum::<f64>() * 1e-3)
}

/// What the report states about the run besides the cases.
pub struct Setup {
    pub adapter: String,
    pub short: String,
    pub storage: String,
    pub frames_dir: PathBuf,
    pub pool: Vec<PathBuf>,
    /// Frames the gate judged (person, empty).
    pub judged: (usize, usize),
    pub forced: bool,
    pub runs: usize,
    pub warmup: usize,
    pub peak: Option<f64>,
}

pub fn run(a: &BenchArgs) -> Result<i32, String> {
    let weights = super::weights_path(a.weights.as_deref())?;
    let frames_dir =
        gated_ssd::locate::demo_frames(a.frames.as_deref(), &[]).map_err(|e| format!("{e} (or pass --frames DIR)"))?;
    let ctx = GpuContext::new().map_err(|e| e.to_string())?;
    let adapter = ctx.report().to_string();
    eprintln!("adapter: {adapter}");
    // The paper's plan; with weights that have an early gate, the cascade's plan beside it.
    let opts = DetectorOptions {
        profile: true,
        max_batch: 6,
        f16_storage: a.f16.then_some(true),
        early_gate: false,
        ..Default::default()
    };
    let mut det = Detector::from_path(ctx.clone(), &weights, opts.clone()).map_err(|e| e.to_string())?;
    let mut cascade = match det.info().early_gate_width {
        Some(_) if !a.forced => {
            let opts = DetectorOptions { early_gate: true, ..opts };
            Some(Detector::from_path(ctx.clone(), &weights, opts).map_err(|e| e.to_string())?)
        }
        _ => None,
    };
    let storage = super::storage_line(det.plan_stats());
    eprintln!("{storage}");
    let peak = if a.no_peak {
        None
    } else {
        let p = super::fma_peak::measure_fma_peak(&ctx, 9).map_err(|e| e.to_string())?;
        eprintln!("FMA peak: {p:.1} GFLOP/s");
        Some(p)
    };
    let pool = load_pool(&frames_dir)?;
    if pool.is_empty() {
        return Err(format!("no frames in {}", frames_dir.display()));
    }
    let imgs: Vec<&DynamicImage> = pool.iter().map(|p| &p.1).collect();
    let (pos, neg, judged) = classify(&mut det, &pool, a.forced, &frames_dir)?;
    let op_table = if a.per_op { per_op_table(&det, &imgs)? } else { String::new() };
    let (runs, warmup) = (a.runs as usize, a.warmup as usize);
    let mut cases = Vec::new();
    let mut stream_md = String::new();
    for &k in &a.cases {
        let mut case = run_case((&mut det, cascade.as_mut()), k, (&pos, &neg), a.forced, (runs, warmup))?;
        if a.stream {
            case.stream = Some(stream_case(&mut det, k, (&pos, &neg), runs, warmup)?);
        }
        cases.push(case);
    }
    if a.stream {
        stream_md = stream_table(&cases);
        eprintln!("{stream_md}");
    }
    let setup = Setup {
        adapter,
        short: ctx.report().name.clone(),
        storage,
        frames_dir,
        pool: pool.into_iter().map(|p| p.0).collect(),
        judged,
        forced: a.forced,
        runs,
        warmup,
        peak,
    };
    let extra = op_table + &stream_md;
    super::bench_report::write(&setup, det.plan_stats(), &cases, &extra, &a.out, a.json.as_deref())?;
    Ok(0)
}

/// Person frames, empty frames, and how many of each the gate judged.
type Classified<'p> = (Vec<&'p DynamicImage>, Vec<&'p DynamicImage>, (usize, usize));

/// Classify the pool with the real gate: (person frames, empty frames, how many of each the
/// gate judged). Forced runs then use every frame either way, positives forced by position.
fn classify<'p>(
    det: &mut Detector,
    pool: &'p [(PathBuf, DynamicImage)],
    forced: bool,
    frames_dir: &Path,
) -> Result<Classified<'p>, String> {
    det.set_gate_mode(GateMode::Gated);
    let imgs: Vec<&DynamicImage> = pool.iter().map(|p| &p.1).collect();
    let first = det.run(&imgs, false).map_err(|e| e.to_string())?;
    let (mut pos, mut neg) = (Vec::new(), Vec::new());
    for ((path, img), f) in pool.iter().zip(&first.frames) {
        let f = f.as_ref().map_err(|e| e.to_string())?;
        let judged = if f.dispatched { "person" } else { "empty" };
        eprintln!("  {}: p(person) {:.3} -> {judged}", path.display(), f.gate_prob.unwrap_or(f32::NAN));
        if f.dispatched {
            pos.push(img)
        } else {
            neg.push(img)
        }
    }
    if !forced && (pos.is_empty() || neg.is_empty()) {
        return Err(format!(
            "the gate (threshold {}) judged {} of {} frames in {} positive: need both kinds for real-frame cases (or --forced)",
            det.gate_threshold(),
            pos.len(),
            pool.len(),
            frames_dir.display()
        ));
    }
    let judged = (pos.len(), neg.len());
    if forced {
        pos = imgs.clone();
        neg = imgs;
    }
    Ok((pos, neg, judged))
}

/// Every launch timed alone on one batch of six: per kernel type, then the 25 most expensive
/// launches, as markdown.
fn per_op_table(det: &Detector, imgs: &[&DynamicImage]) -> Result<String, String> {
    let batch: Vec<&DynamicImage> = (0..6).map(|i| imgs[i % imgs.len()]).collect();
    // Each launch's median over PER_OP_REPS profiles: one timing per launch is at the mercy
    // of this machine's scheduling spikes (single launches measured up to 4x slow).
    let bar = progress::bar(PER_OP_REPS as u64, "per-op");
    let mut reps: Vec<Vec<gated_ssd::OpTime>> = Vec::new();
    for _ in 0..PER_OP_REPS {
        reps.push(det.profile_ops(&batch).map_err(|e| e.to_string())?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let mut ops = reps[0].clone();
    for (i, o) in ops.iter_mut().enumerate() {
        let t: Vec<f64> = reps.iter().map(|r| r[i].ms).collect();
        o.ms = Stats::of(&t).map_or(o.ms, |s| s.median);
    }
    let total: f64 = ops.iter().map(|o| o.ms).sum();
    let mut by_kernel: std::collections::BTreeMap<String, (f64, u64, usize)> = Default::default();
    for o in &ops {
        let e = by_kernel.entry(o.kernel.clone()).or_default();
        e.0 += o.ms;
        e.1 += o.macs;
        e.2 += 1;
    }
    let gflops = |macs: u64, ms: f64| 2.0 * macs as f64 / (ms * 1e-3) / 1e9;
    let mut t = format!("\nPer kernel, one batch of six, each launch timed alone, median of {PER_OP_REPS} (sum {total:.1} ms):\n\n| kernel | launches | ms | share | GFLOP/s |\n|---|---|---|---|---|\n");
    for (k, (ms, macs, n)) in &by_kernel {
        t += &format!("| {k} | {n} | {ms:.2} | {:.0} % | {:.1} |\n", 100.0 * ms / total, gflops(*macs, *ms));
    }
    ops.sort_by(|a, b| b.ms.total_cmp(&a.ms));
    t += "\n| launch | kernel | stage | ms | GFLOP/s |\n|---|---|---|---|---|\n";
    for o in ops.iter().take(25) {
        t += &format!("| {} | {} | {} | {:.2} | {:.1} |\n", o.name, o.kernel, o.stage, o.ms, gflops(o.macs, o.ms));
    }
    eprintln!("{t}");
    Ok(t)
}

/// Case k: `warmup + runs` batches of six, k with people (positions rotating over the
/// cameras), each run by the default SSD, the gated SSD, (unless forced) the GPU-driven gate
/// and (with an early gate) the cascade, interleaved.
fn run_case(
    (det, mut cascade): (&mut Detector, Option<&mut Detector>),
    k: u32,
    (pos, neg): (&[&DynamicImage], &[&DynamicImage]),
    forced: bool,
    (runs, warmup): (usize, usize),
) -> Result<Case, String> {
    let mut c = Case {
        k,
        default: Series::default(),
        gated: Series::default(),
        gated_gpu: Series::default(),
        cascade: Series::default(),
        cascade_dispatched: 0,
        stream: None,
    };
    let bar = progress::bar((warmup + runs) as u64, &format!("k={k}"));
    for b in 0..warmup + runs {
        let (flags, batch) = case_batch(k, b, (pos, neg));
        det.set_gate_mode(GateMode::Off);
        let d = det.run(&batch, false).map_err(|e| e.to_string())?;
        det.set_gate_mode(GateMode::Gated);
        let ro = RunOptions { force_dispatch: forced.then_some(flags.as_slice()), ..Default::default() };
        let g = det.run_with(&batch, &ro).map_err(|e| e.to_string())?;
        if g.timing.dispatched != k as usize {
            return Err(format!("case k={k}, batch {b}: the gate dispatched {} frames", g.timing.dispatched));
        }
        // The GPU-driven gate (no host round trip) on the same batch, when the decision is
        // the gate's own.
        let gg = if forced {
            None
        } else {
            det.set_gpu_gate(true);
            let r = det.run(&batch, false).map_err(|e| e.to_string());
            det.set_gpu_gate(false);
            Some(r?)
        };
        // The cascade decides as the gated SSD does (host readback on CPU adapters).
        let cc = match cascade.as_deref_mut() {
            Some(cd) => Some(cd.run(&batch, false).map_err(|e| e.to_string())?),
            None => None,
        };
        if b >= warmup {
            c.default.push(&d.timing);
            c.gated.push(&g.timing);
            if let Some(gg) = &gg {
                c.gated_gpu.push(&gg.timing);
            }
            if let Some(cc) = &cc {
                c.cascade.push(&cc.timing);
                c.cascade_dispatched += cc.timing.dispatched;
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    report_case(&c);
    Ok(c)
}

/// Batch `b` of case k: which of the six frames have people (positions rotating over the
/// cameras), and the frames.
fn case_batch<'p>(
    k: u32,
    b: usize,
    (pos, neg): (&[&'p DynamicImage], &[&'p DynamicImage]),
) -> (Vec<bool>, Vec<&'p DynamicImage>) {
    let flags: Vec<bool> = (0..6).map(|c| ((c + b) % 6) < k as usize).collect();
    let batch = flags
        .iter()
        .enumerate()
        .map(|(c, &p)| {
            let list = if p { pos } else { neg };
            list[(b * 6 + c) % list.len()]
        })
        .collect();
    (flags, batch)
}

/// Case k's batches through `Detector::stream`, default SSD then GPU-driven gate, each after
/// an untimed stream of the warm-up batches (the first stream also builds the second runtime).
fn stream_case(
    det: &mut Detector,
    k: u32,
    frames: (&[&DynamicImage], &[&DynamicImage]),
    runs: usize,
    warmup: usize,
) -> Result<(Streamed, Streamed), String> {
    let batches: Vec<Vec<&DynamicImage>> = (0..warmup + runs).map(|b| case_batch(k, b, frames).1).collect();
    let one = |det: &Detector| -> Result<Streamed, String> {
        det.stream(&batches[..warmup.max(1)], |_, _| ()).map_err(|e| e.to_string())?;
        let mut s = Streamed { frames: 6 * runs, ..Default::default() };
        let t = std::time::Instant::now();
        det.stream(&batches[warmup..], |_, r| s.latency.push(r.timing.total_ms)).map_err(|e| e.to_string())?;
        s.wall_ms = t.elapsed().as_secs_f64() * 1e3;
        Ok(s)
    };
    det.set_gate_mode(GateMode::Off);
    let default = one(det)?;
    det.set_gate_mode(GateMode::Gated);
    det.set_gpu_gate(true);
    let gated = one(det);
    det.set_gpu_gate(false);
    Ok((default, gated?))
}

/// Throughput and median latency per batch, batch by batch and streamed, as markdown.
fn stream_table(cases: &[Case]) -> String {
    let mut t = String::from("\nBatch by batch vs `Detector::stream` (two batches in flight), wall clock: frames/s and median latency per batch of six\n\n| k | mode | batch frames/s | batch median ms | stream frames/s | stream median latency ms |\n|---|---|---|---|---|---|\n");
    for c in cases {
        let Some((sd, sg)) = &c.stream else { continue };
        for (mode, series, streamed) in [("default", &c.default, sd), ("gated (GPU-driven)", &c.gated_gpu, sg)] {
            let med = |v: &[f64]| Stats::of(v).unwrap_or_default().median;
            t += &format!(
                "| {} | {mode} | {:.2} | {:.1} | {:.2} | {:.1} |\n",
                c.k,
                batch_fps(series),
                med(&series.wall),
                streamed.fps(),
                med(&streamed.latency)
            );
        }
    }
    t
}

fn report_case(c: &Case) {
    let (dm, gm) = (c.default.main().unwrap_or_default(), c.gated.main().unwrap_or_default());
    eprintln!(
        "k={}: default {:.2} ms, gated {:.2} ms ({:+.1} %)",
        c.k,
        dm.mean,
        gm.mean,
        100.0 * (gm.mean / dm.mean - 1.0)
    );
    if let Some(cm) = c.cascade.main() {
        let batches = c.cascade.wall.len();
        eprintln!(
            "      cascade {:.2} ms ({:+.1} %), dispatched {} of the {} person frames",
            cm.mean,
            100.0 * (cm.mean / dm.mean - 1.0),
            c.cascade_dispatched,
            c.k as usize * batches
        );
    }
    if let Some(w) = Stats::of(&c.gated_gpu.wall) {
        let med = |s: &Series| Stats::of(&s.wall).unwrap_or_default().median;
        eprintln!(
            "      wall medians: default {:.2} ms, gated (host readback) {:.2} ms, gated (GPU-driven) {:.2} ms",
            med(&c.default),
            med(&c.gated),
            w.median
        );
    }
}
