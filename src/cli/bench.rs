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

use super::args::Args;

pub const USAGE: &str = "\
gated-ssd bench [--weights FILE] [--frames DIR] [--runs N] [--warmup N] [--cases K,K,..]
                [--json OUT] [--out DIR] [--forced] [--no-peak] [--per-op] [--f16]

  --weights FILE   weights (default weights/person.safetensors)
  --frames DIR     pool of real frames; each is classified by the real gate into person /
                   empty (default examples/six_cam/frames)
  --runs N         batches of six per case (default 50: the paper's 300 images)
  --warmup N       untimed batches before each case (default 2)
  --cases LIST     values of k to run (default 0,1,2,3,4,5,6)
  --json OUT       machine-readable results
  --out DIR        where table.md and the plot go (default out/bench)
  --forced         synthetic use: the gate is run but its decision is forced (positives are
                   the frames marked as such by position); labelled as forced in the output
  --no-peak        skip the FMA peak measurement
  --per-op         also time every kernel launch on its own (one batch of six, median of 5) and list
                   them by time, with achieved GFLOP/s
  --f16            store feature maps as f16 (where the adapter has shader-f16)";

/// Profiles of every launch behind `--per-op` (the median is reported).
const PER_OP_REPS: usize = 5;

/// The paper's Table I (ms): (k, default mean, min, max, sd, gated mean, min, max, sd).
const PAPER_1070: [(u32, [f64; 8]); 7] = [
    (0, [49.80, 49.58, 50.66, 0.25, 38.5, 38.19, 39.65, 0.31]),
    (1, [49.80, 49.58, 50.66, 0.25, 40.72, 40.17, 41.35, 0.22]),
    (2, [49.80, 49.58, 50.66, 0.25, 42.61, 42.34, 43.62, 0.30]),
    (3, [49.80, 49.58, 50.66, 0.25, 44.40, 44.14, 45.15, 0.24]),
    (4, [49.80, 49.58, 50.66, 0.25, 46.24, 45.89, 46.92, 0.23]),
    (5, [49.80, 49.58, 50.66, 0.25, 48.21, 47.87, 49.11, 0.32]),
    (6, [49.80, 49.58, 50.66, 0.25, 50.82, 50.56, 51.91, 0.26]),
];
const PAPER_XAVIER: [(u32, [f64; 8]); 7] = [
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

    fn json(&self) -> Value {
        json!({"mean": self.mean, "min": self.min, "max": self.max, "sd": self.sd, "median": self.median})
    }
}

/// What one mode of one case recorded, batch by batch.
#[derive(Default)]
struct Series {
    wall: Vec<f64>,
    gpu: Vec<f64>,
    stages: std::collections::BTreeMap<&'static str, Vec<f64>>,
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
                _ => "gpu.extras+heads",
            };
            self.stages.entry(key).or_default().push(*v);
        }
    }

    fn json(&self) -> Value {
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
    fn reported(&self) -> &[f64] {
        if self.gpu.is_empty() {
            &self.wall
        } else {
            &self.gpu
        }
    }

    /// Statistics of [`Series::reported`].
    fn main(&self) -> Option<Stats> {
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

pub fn run(argv: &[String]) -> Result<i32, String> {
    let a = Args::parse(
        argv,
        &["weights", "frames", "runs", "warmup", "cases", "json", "out"],
        &["forced", "no-peak", "per-op", "f16", "help"],
    )?;
    if a.flag("help") {
        println!("{USAGE}");
        return Ok(0);
    }
    let runs: usize = a.parsed("runs")?.unwrap_or(50);
    let warmup: usize = a.parsed("warmup")?.unwrap_or(2);
    let cases: Vec<u32> = match a.value("cases") {
        Some(s) => s
            .split(',')
            .map(|k| k.trim().parse::<u32>().map_err(|_| format!("--cases: bad k {k:?}")))
            .collect::<Result<_, _>>()?,
        None => (0..=6).collect(),
    };
    if runs == 0 || cases.iter().any(|&k| k > 6) {
        return Err("--runs must be at least 1 and every k in 0..=6".into());
    }
    let forced = a.flag("forced");
    let weights = a.value("weights").map(PathBuf::from).unwrap_or_else(super::default_weights);
    let frames_dir = a
        .value("frames")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/six_cam/frames"));
    let out_dir = PathBuf::from(a.value("out").unwrap_or("out/bench"));

    let ctx = GpuContext::new().map_err(|e| e.to_string())?;
    let adapter = ctx.report().to_string();
    eprintln!("adapter: {adapter}");
    let f16 = a.flag("f16").then_some(true);
    let opts = DetectorOptions { profile: true, max_batch: 6, f16_storage: f16, ..Default::default() };
    let mut det = Detector::from_path(ctx.clone(), &weights, opts).map_err(|e| e.to_string())?;
    let storage = super::storage_line(det.plan_stats());
    eprintln!("{storage}");
    let peak = if a.flag("no-peak") {
        None
    } else {
        let p = super::fma_peak::measure_fma_peak(&ctx, 9).map_err(|e| e.to_string())?;
        eprintln!("FMA peak: {p:.1} GFLOP/s");
        Some(p)
    };

    // Classify the pool with the real gate.
    let pool = load_pool(&frames_dir)?;
    if pool.is_empty() {
        return Err(format!("no frames in {}", frames_dir.display()));
    }
    det.set_gate_mode(GateMode::Gated);
    let imgs: Vec<&DynamicImage> = pool.iter().map(|p| &p.1).collect();
    let first = det.run(&imgs, false).map_err(|e| e.to_string())?;
    let mut pos = Vec::new();
    let mut neg = Vec::new();
    for ((path, img), f) in pool.iter().zip(&first.frames) {
        let f = f.as_ref().map_err(|e| e.to_string())?;
        eprintln!(
            "  {}: p(person) {:.3} -> {}",
            path.display(),
            f.gate_prob.unwrap_or(f32::NAN),
            if f.dispatched { "person" } else { "empty" }
        );
        if f.dispatched {
            pos.push(img)
        } else {
            neg.push(img)
        }
    }
    if !forced && (pos.is_empty() || neg.is_empty()) {
        return Err(format!(
            "the gate (threshold {}) judged {} of {} frames in {} positive: need both kinds for real-frame cases (or --forced)",
            det.gate_threshold(), pos.len(), pool.len(), frames_dir.display()
        ));
    }
    // What the gate judged, for the report (forced runs then use every frame either way).
    let judged = (pos.len(), neg.len());
    if forced {
        // Any frames will do: positives are forced by position.
        pos = imgs.clone();
        neg = imgs.clone();
    }

    let mut op_table = String::new();
    if a.flag("per-op") {
        let batch: Vec<&DynamicImage> = (0..6).map(|i| imgs[i % imgs.len()]).collect();
        // Each launch's median over PER_OP_REPS profiles: one timing per launch is at the mercy
        // of this machine's scheduling spikes (single launches measured up to 4x slow).
        let reps: Vec<Vec<gated_ssd::OpTime>> =
            (0..PER_OP_REPS).map(|_| det.profile_ops(&batch)).collect::<Result<_, _>>().map_err(|e| e.to_string())?;
        let mut ops = reps[0].clone();
        for (i, o) in ops.iter_mut().enumerate() {
            let t: Vec<f64> = reps.iter().map(|r| r[i].ms).collect();
            o.ms = Stats::of(&t).map_or(o.ms, |s| s.median);
        }
        let total: f64 = ops.iter().map(|o| o.ms).sum();
        // Per kernel type, then the 25 most expensive launches.
        let mut by_kernel: std::collections::BTreeMap<String, (f64, u64, usize)> = Default::default();
        for o in &ops {
            let e = by_kernel.entry(o.kernel.clone()).or_default();
            e.0 += o.ms;
            e.1 += o.macs;
            e.2 += 1;
        }
        op_table += &format!("\nPer kernel, one batch of six, each launch timed alone, median of {PER_OP_REPS} (sum {total:.1} ms):\n\n| kernel | launches | ms | share | GFLOP/s |\n|---|---|---|---|---|\n");
        for (k, (ms, macs, n)) in &by_kernel {
            op_table += &format!(
                "| {k} | {n} | {ms:.2} | {:.0} % | {:.1} |\n",
                100.0 * ms / total,
                2.0 * *macs as f64 / (ms * 1e-3) / 1e9
            );
        }
        ops.sort_by(|a, b| b.ms.total_cmp(&a.ms));
        op_table += "\n| launch | kernel | stage | ms | GFLOP/s |\n|---|---|---|---|---|\n";
        for o in ops.iter().take(25) {
            op_table += &format!(
                "| {} | {} | {} | {:.2} | {:.1} |\n",
                o.name,
                o.kernel,
                o.stage,
                o.ms,
                2.0 * o.macs as f64 / (o.ms * 1e-3) / 1e9
            );
        }
        eprintln!("{op_table}");
    }

    let mut results = Vec::new();
    for &k in &cases {
        let mut default = Series::default();
        let mut gated = Series::default();
        let mut gated_gpu = Series::default();
        for b in 0..warmup + runs {
            let flags: Vec<bool> = (0..6).map(|c| ((c + b) % 6) < k as usize).collect();
            let batch: Vec<&DynamicImage> = flags
                .iter()
                .enumerate()
                .map(|(c, &p)| {
                    let list = if p { &pos } else { &neg };
                    list[(b * 6 + c) % list.len()]
                })
                .collect();
            det.set_gate_mode(GateMode::Off);
            let d = det.run(&batch, false).map_err(|e| e.to_string())?;
            det.set_gate_mode(GateMode::Gated);
            let ro = RunOptions { keep_raw: false, force_dispatch: forced.then_some(flags.as_slice()) };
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
            if b >= warmup {
                default.push(&d.timing);
                gated.push(&g.timing);
                if let Some(gg) = &gg {
                    gated_gpu.push(&gg.timing);
                }
            }
        }
        let (dm, gm) = (default.main().unwrap_or_default(), gated.main().unwrap_or_default());
        eprintln!(
            "k={k}: default {:.2} ms, gated {:.2} ms ({:+.1} %)",
            dm.mean,
            gm.mean,
            100.0 * (gm.mean / dm.mean - 1.0)
        );
        if let Some(w) = Stats::of(&gated_gpu.wall) {
            let med = |s: &Series| Stats::of(&s.wall).unwrap_or_default().median;
            eprintln!(
                "      wall medians: default {:.2} ms, gated (host readback) {:.2} ms, gated (GPU-driven) {:.2} ms",
                med(&default),
                med(&gated),
                w.median
            );
        }
        results.push((k, default, gated, gated_gpu));
    }

    let macs = det.plan_stats().macs.clone();
    let has_gpu = results.iter().all(|(_, d, g, _)| !d.gpu.is_empty() && !g.gpu.is_empty());
    let clock = if has_gpu { "GPU time (timestamp queries)" } else { "wall time (no timestamp queries)" };
    let mut md = String::new();
    md += &format!(
        "Adapter: {adapter}\n\n{storage}.\n\nInputs: {} frames from {} ({} judged person, {} empty by the gate{}), {runs} batches of six per case, {warmup} warm-up batches; reported clock: {clock}.\n\n",
        pool.len(),
        frames_dir.display(),
        judged.0,
        judged.1,
        if forced { "; FORCED gate decisions: every frame serves as a person or an empty one by its position" } else { "" }
    );
    md += "| Case | frames with / without people | Equipment | default mean, ms | min | max | SD | gated mean, ms | min | max | SD | gain, % |\n";
    md += "|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    let short = ctx.report().name.clone();
    for (k, d, g, _) in &results {
        let case = format!("{}", k + 1);
        let comp = format!("{k} / {}", 6 - k);
        let row = |label: String, dm: Stats, gm: Stats| {
            format!(
                "| {case} | {comp} | {label} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:+.2} |\n",
                dm.mean, dm.min, dm.max, dm.sd, gm.mean, gm.min, gm.max, gm.sd, 100.0 * (gm.mean / dm.mean - 1.0)
            )
        };
        if has_gpu {
            md += &row(format!("{short}, GPU time"), Stats::of(&d.gpu).unwrap(), Stats::of(&g.gpu).unwrap());
        }
        md += &row(format!("{short}, wall time"), Stats::of(&d.wall).unwrap(), Stats::of(&g.wall).unwrap());
        for (label, table) in [("paper: GTX 1070", &PAPER_1070), ("paper: Jetson Xavier", &PAPER_XAVIER)] {
            if let Some((_, p)) = table.iter().find(|(pk, _)| pk == k) {
                let s = |i: usize| Stats { mean: p[i], min: p[i + 1], max: p[i + 2], sd: p[i + 3], median: f64::NAN };
                md += &row(label.to_string(), s(0), s(4));
            }
        }
    }
    // Per-stage medians (ms) and achieved GFLOP/s.
    md += "\nPer stage, median ms per batch of six (k = 6 for extras+heads):\n\n| stage | default | gated (k=0) | gated (k=6) | GFLOP/s |\n|---|---|---|---|---|\n";
    let stage_med = |s: &Series, key: &str| s.stages.get(key).and_then(|v| Stats::of(v)).map(|s| s.median);
    let pick = |k: u32| results.iter().find(|r| r.0 == k);
    let keys = [
        "gpu.preprocess",
        "gpu.backbone",
        "gpu.gate",
        "gpu.extras+heads",
        "host.prepare",
        "host.backbone_gate_until_readback",
        "host.decide",
        "host.heads_until_readback",
        "host.decode_nms",
    ];
    let stage_macs = |key: &str| match key {
        "gpu.backbone" => macs.get("backbone").copied(),
        "gpu.gate" => macs.get("gate").copied(),
        "gpu.extras+heads" => macs.get("extras+heads").copied(),
        _ => None,
    };
    let mut stage_json = serde_json::Map::new();
    for key in keys {
        let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
        let d = pick(6).or(results.first()).and_then(|r| stage_med(&r.1, key));
        let g0 = pick(0).and_then(|r| stage_med(&r.2, key));
        let g6 = pick(6).and_then(|r| stage_med(&r.2, key));
        let gflops = stage_macs(key).zip(d.or(g6)).map(|(m, t)| 6.0 * 2.0 * m as f64 / (t * 1e-3) / 1e9);
        md += &format!(
            "| {key} | {} | {} | {} | {} |\n",
            fmt(d),
            fmt(g0),
            fmt(g6),
            gflops.map_or("-".into(), |g| format!("{g:.1}"))
        );
        stage_json
            .insert(key.to_string(), json!({"default_ms": d, "gated_k0_ms": g0, "gated_k6_ms": g6, "gflops": gflops}));
    }
    let total_macs: u64 = ["backbone", "extras+heads"].iter().filter_map(|k| macs.get(k)).sum();
    let gflops_at = |ms: f64| 6.0 * 2.0 * total_macs as f64 / (ms * 1e-3) / 1e9;
    let whole_gflops = pick(6).or(results.first()).and_then(|r| r.1.main()).map(|s| gflops_at(s.median));
    // Every default batch does the same work whatever k, so the median over all of them is the
    // steadier figure when the host has a slow spell during one case.
    let all_default: Vec<f64> = results.iter().flat_map(|r| r.1.reported().iter().copied()).collect();
    let all_gflops = Stats::of(&all_default).map(|s| gflops_at(s.median));
    if let (Some(g), Some(p)) = (whole_gflops, peak) {
        md += &format!(
            "\nWhole default network: {g:.1} GFLOP/s = {:.0} % of the measured FMA peak ({p:.1} GFLOP/s).\n",
            100.0 * g / p
        );
        if let (Some(a), true) = (all_gflops, results.len() > 1) {
            md += &format!(
                "Over all {} default batches of every case: {a:.1} GFLOP/s = {:.0} % of that peak.\n",
                all_default.len(),
                100.0 * a / p
            );
        }
    }
    md += &op_table;
    // The paper's Fig. 7: gain of the gated SSD over the default, against k.
    let gain = |d: &[f64], g: &[f64]| match (Stats::of(d), Stats::of(g)) {
        (Some(d), Some(g)) => 100.0 * (g.mean / d.mean - 1.0),
        _ => f64::NAN,
    };
    let mut series = Vec::new();
    if has_gpu {
        series.push(gated_ssd::draw::chart::Series {
            label: format!("{short}, GPU time"),
            color: [220, 60, 30],
            points: results.iter().map(|(k, d, g, _)| (*k as f64, gain(&d.gpu, &g.gpu))).collect(),
            dashed: false,
        });
    }
    series.push(gated_ssd::draw::chart::Series {
        label: format!("{short}, wall time"),
        color: [240, 150, 30],
        points: results.iter().map(|(k, d, g, _)| (*k as f64, gain(&d.wall, &g.wall))).collect(),
        dashed: false,
    });
    for (label, table, color) in
        [("paper: GTX 1070", &PAPER_1070, [40, 110, 200]), ("paper: Jetson Xavier", &PAPER_XAVIER, [60, 160, 80])]
    {
        series.push(gated_ssd::draw::chart::Series {
            label: label.into(),
            color,
            points: table.iter().map(|(k, p)| (*k as f64, 100.0 * (p[4] / p[0] - 1.0))).collect(),
            dashed: true,
        });
    }
    let chart = gated_ssd::draw::chart::Chart {
        title: "Gated vs default SSD, batches of six frames".into(),
        x_label: "frames with people (of 6)".into(),
        y_label: "time change, %".into(),
        series,
    };
    std::fs::create_dir_all(&out_dir).map_err(|e| format!("{}: {e}", out_dir.display()))?;
    std::fs::write(out_dir.join("table.md"), &md).map_err(|e| e.to_string())?;
    chart
        .render(900, 560)
        .save(out_dir.join("gain.png"))
        .map_err(|e| format!("{}: {e}", out_dir.join("gain.png").display()))?;
    println!("{md}");
    eprintln!("wrote {} and {}", out_dir.join("table.md").display(), out_dir.join("gain.png").display());

    if let Some(out) = a.value("json") {
        let cases_json: Vec<Value> = results
            .iter()
            .map(|(k, d, g, gg)| {
                let mut c = json!({"k": k, "default": d.json(), "gated": g.json()});
                if !gg.wall.is_empty() {
                    c["gated_gpu_driven"] = gg.json();
                }
                c
            })
            .collect();
        let doc = json!({
            "adapter": adapter,
            "feature_maps": format!("{:?}", det.plan_stats().maps).to_lowercase(),
            "forced_gate": forced,
            "runs": runs,
            "frames": pool.iter().map(|p| p.0.display().to_string()).collect::<Vec<_>>(),
            "fma_peak_gflops": peak,
            "macs_per_frame": macs,
            "whole_network_gflops": whole_gflops,
            "whole_network_gflops_all_cases": all_gflops,
            "stages": stage_json,
            "cases": cases_json,
        });
        let text = serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())?;
        std::fs::write(out, text).map_err(|e| format!("--json {out}: {e}"))?;
        eprintln!("wrote {out}");
    }
    Ok(0)
}
