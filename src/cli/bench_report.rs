//! The report of `gated-ssd bench`: the markdown table (with the paper's figures beside this
//! adapter's), per-stage medians and achieved GFLOP/s, the gain chart (the paper's Fig. 7) and
//! the JSON document.

use std::path::Path;

use gated_ssd::PlanStats;
use serde_json::{json, Value};

use super::bench::{Case, Series, Setup, Stats, PAPER_1070, PAPER_XAVIER};

/// Write `table.md` and `gain.png` into `out_dir` (and print the table), and the JSON document
/// to `json_out` when asked for.
pub fn write(
    s: &Setup,
    stats: &PlanStats,
    cases: &[Case],
    op_table: &str,
    out_dir: &Path,
    json_out: Option<&Path>,
) -> Result<(), String> {
    let has_gpu = cases.iter().all(|c| !c.default.gpu.is_empty() && !c.gated.gpu.is_empty());
    let mut md = header(s, has_gpu) + &case_rows(s, cases, has_gpu);
    let (stage_md, stage_json) = stages(stats, cases);
    md += &stage_md;
    let gflops = Gflops::of(stats, cases);
    md += &gflops.markdown(s.peak, cases.len());
    md += op_table;
    std::fs::create_dir_all(out_dir).map_err(|e| format!("{}: {e}", out_dir.display()))?;
    std::fs::write(out_dir.join("table.md"), &md)
        .map_err(|e| format!("{}: {e}", out_dir.join("table.md").display()))?;
    let png = out_dir.join("gain.png");
    chart(s, cases, has_gpu).render(900, 560).save(&png).map_err(|e| format!("{}: {e}", png.display()))?;
    println!("{md}");
    eprintln!("wrote {} and {}", out_dir.join("table.md").display(), png.display());
    if let Some(out) = json_out {
        let doc = json_doc(s, stats, cases, stage_json, &gflops);
        let text = serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())?;
        std::fs::write(out, text).map_err(|e| format!("--json {}: {e}", out.display()))?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

fn header(s: &Setup, has_gpu: bool) -> String {
    let clock = if has_gpu { "GPU time (timestamp queries)" } else { "wall time (no timestamp queries)" };
    let forced = if s.forced {
        "; FORCED gate decisions: every frame serves as a person or an empty one by its position"
    } else {
        ""
    };
    format!(
        "Adapter: {}\n\n{}.\n\nInputs: {} frames from {} ({} judged person, {} empty by the gate{forced}), {} batches of six per case, {} warm-up batches; reported clock: {clock}.\n\n",
        s.adapter,
        s.storage,
        s.pool.len(),
        s.frames_dir.display(),
        s.judged.0,
        s.judged.1,
        s.runs,
        s.warmup,
    )
}

/// One row per case and clock, then the paper's rows for the same k; with an early gate, the
/// cascade's mean and gain in two more columns.
fn case_rows(s: &Setup, cases: &[Case], has_gpu: bool) -> String {
    let cascade = cases.iter().any(|c| !c.cascade.wall.is_empty());
    let mut md = String::from("| Case | frames with / without people | Equipment | default mean, ms | min | max | SD | gated mean, ms | min | max | SD | gain, % |");
    md += if cascade { " cascade mean, ms | cascade gain, % |\n" } else { "\n" };
    md += "|---|---|---|---|---|---|---|---|---|---|---|---|";
    md += if cascade { "---|---|\n" } else { "\n" };
    for c in cases {
        let (case, comp) = (format!("{}", c.k + 1), format!("{} / {}", c.k, 6 - c.k));
        let row = |label: String, dm: Stats, gm: Stats, cm: Option<Stats>| {
            let gain = |m: f64| 100.0 * (m / dm.mean - 1.0);
            let mut r = format!(
                "| {case} | {comp} | {label} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:+.2} |",
                dm.mean, dm.min, dm.max, dm.sd, gm.mean, gm.min, gm.max, gm.sd, gain(gm.mean)
            );
            if cascade {
                r += &cm.map_or(" - | - |".into(), |cm| format!(" {:.2} | {:+.2} |", cm.mean, gain(cm.mean)));
            }
            r + "\n"
        };
        let st = |v: &[f64]| Stats::of(v).unwrap_or_default();
        if has_gpu {
            md +=
                &row(format!("{}, GPU time", s.short), st(&c.default.gpu), st(&c.gated.gpu), Stats::of(&c.cascade.gpu));
        }
        let wall = Stats::of(&c.cascade.wall);
        md += &row(format!("{}, wall time", s.short), st(&c.default.wall), st(&c.gated.wall), wall);
        for (label, table) in [("paper: GTX 1070", &PAPER_1070), ("paper: Jetson Xavier", &PAPER_XAVIER)] {
            if let Some((_, p)) = table.iter().find(|(pk, _)| *pk == c.k) {
                let s = |i: usize| Stats { mean: p[i], min: p[i + 1], max: p[i + 2], sd: p[i + 3], median: f64::NAN };
                md += &row(label.to_string(), s(0), s(4), None);
            }
        }
    }
    if cascade {
        let lost: Vec<String> = cases
            .iter()
            .filter(|c| c.k > 0)
            .map(|c| format!("k={}: {} of {}", c.k, c.cascade_dispatched, c.k as usize * c.cascade.wall.len()))
            .collect();
        md += &format!("\nPerson frames the cascade dispatched: {}.\n", lost.join(", "));
    }
    md
}

/// Per-stage medians (ms) and achieved GFLOP/s, as markdown and as JSON.
fn stages(stats: &PlanStats, cases: &[Case]) -> (String, serde_json::Map<String, Value>) {
    let mut md = String::from("\nPer stage, median ms per batch of six (k = 6 for extras+heads):\n\n| stage | default | gated (k=0) | gated (k=6) | cascade (k=0) | GFLOP/s |\n|---|---|---|---|---|---|\n");
    let stage_med = |s: &Series, key: &str| s.stages.get(key).and_then(|v| Stats::of(v)).map(|s| s.median);
    let pick = |k: u32| cases.iter().find(|c| c.k == k);
    let keys = [
        "gpu.preprocess",
        "gpu.backbone",
        "gpu.early_gate",
        "gpu.features.6-8",
        "gpu.gate",
        "gpu.extras+heads",
        "host.prepare",
        "host.backbone_gate_until_readback",
        "host.decide",
        "host.heads_until_readback",
        "host.decode_nms",
    ];
    let stage_macs = |key: &str| match key {
        "gpu.backbone" => stats.macs.get("backbone").copied(),
        "gpu.gate" => stats.macs.get("gate").copied(),
        "gpu.extras+heads" => stats.macs.get("extras+heads").copied(),
        _ => None,
    };
    let mut stage_json = serde_json::Map::new();
    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    for key in keys {
        let d = pick(6).or(cases.first()).and_then(|c| stage_med(&c.default, key));
        let g0 = pick(0).and_then(|c| stage_med(&c.gated, key));
        let g6 = pick(6).and_then(|c| stage_med(&c.gated, key));
        let c0 = pick(0).and_then(|c| stage_med(&c.cascade, key));
        if [d, g0, g6, c0].iter().all(Option::is_none) {
            continue; // the cascade's stages without an early gate
        }
        let gflops = stage_macs(key).zip(d.or(g6)).map(|(m, t)| 6.0 * 2.0 * m as f64 / (t * 1e-3) / 1e9);
        let g = gflops.map_or("-".into(), |g| format!("{g:.1}"));
        md += &format!("| {key} | {} | {} | {} | {} | {g} |\n", fmt(d), fmt(g0), fmt(g6), fmt(c0));
        let v = json!({"default_ms": d, "gated_k0_ms": g0, "gated_k6_ms": g6, "cascade_k0_ms": c0, "gflops": gflops});
        stage_json.insert(key.to_string(), v);
    }
    (md, stage_json)
}

/// Achieved GFLOP/s of the whole default network.
struct Gflops {
    /// At the median default batch of case k = 6 (else the first case).
    whole: Option<f64>,
    /// At the median of every default batch of every case.
    all_cases: Option<f64>,
    /// How many default batches that median is over.
    batches: usize,
}

impl Gflops {
    fn of(stats: &PlanStats, cases: &[Case]) -> Self {
        let total_macs: u64 = ["backbone", "extras+heads"].iter().filter_map(|k| stats.macs.get(k)).sum();
        let at = |ms: f64| 6.0 * 2.0 * total_macs as f64 / (ms * 1e-3) / 1e9;
        let whole =
            cases.iter().find(|c| c.k == 6).or(cases.first()).and_then(|c| c.default.main()).map(|s| at(s.median));
        // Every default batch does the same work whatever k, so the median over all of them is
        // the steadier figure when the host has a slow spell during one case.
        let all: Vec<f64> = cases.iter().flat_map(|c| c.default.reported().iter().copied()).collect();
        Gflops { whole, all_cases: Stats::of(&all).map(|s| at(s.median)), batches: all.len() }
    }

    fn markdown(&self, peak: Option<f64>, cases: usize) -> String {
        let (Some(g), Some(p)) = (self.whole, peak) else { return String::new() };
        let mut md = format!(
            "\nWhole default network: {g:.1} GFLOP/s = {:.0} % of the measured FMA peak ({p:.1} GFLOP/s).\n",
            100.0 * g / p
        );
        if let (Some(a), true) = (self.all_cases, cases > 1) {
            md += &format!(
                "Over all {} default batches of every case: {a:.1} GFLOP/s = {:.0} % of that peak.\n",
                self.batches,
                100.0 * a / p
            );
        }
        md
    }
}

/// The paper's Fig. 7: gain of the gated SSD over the default, against k.
fn chart(s: &Setup, cases: &[Case], has_gpu: bool) -> gated_ssd::draw::chart::Chart {
    use gated_ssd::draw::chart::{Chart, Series as Line};
    let gain = |d: &[f64], g: &[f64]| match (Stats::of(d), Stats::of(g)) {
        (Some(d), Some(g)) => 100.0 * (g.mean / d.mean - 1.0),
        _ => f64::NAN,
    };
    let mut series = Vec::new();
    let cascade = cases.iter().any(|c| !c.cascade.wall.is_empty());
    // (clock, its series, colour of the gated line, of the cascade line)
    type Clock = (&'static str, fn(&Series) -> &[f64], [u8; 3], [u8; 3]);
    let clocks: [Clock; 2] = [
        ("GPU time", |s| &s.gpu, [220, 60, 30], [150, 40, 160]),
        ("wall time", |s| &s.wall, [240, 150, 30], [200, 90, 200]),
    ];
    for (clock, of, color, cascade_color) in clocks {
        if clock == "GPU time" && !has_gpu {
            continue;
        }
        series.push(Line {
            label: format!("{}, {clock}", s.short),
            color,
            points: cases.iter().map(|c| (c.k as f64, gain(of(&c.default), of(&c.gated)))).collect(),
            dashed: false,
        });
        if cascade {
            series.push(Line {
                label: format!("{}, cascade, {clock}", s.short),
                color: cascade_color,
                points: cases.iter().map(|c| (c.k as f64, gain(of(&c.default), of(&c.cascade)))).collect(),
                dashed: false,
            });
        }
    }
    for (label, table, color) in
        [("paper: GTX 1070", &PAPER_1070, [40, 110, 200]), ("paper: Jetson Xavier", &PAPER_XAVIER, [60, 160, 80])]
    {
        series.push(Line {
            label: label.into(),
            color,
            points: table.iter().map(|(k, p)| (*k as f64, 100.0 * (p[4] / p[0] - 1.0))).collect(),
            dashed: true,
        });
    }
    Chart {
        title: "Gated vs default SSD, batches of six frames".into(),
        x_label: "frames with people (of 6)".into(),
        y_label: "time change, %".into(),
        series,
    }
}

fn json_doc(
    s: &Setup,
    stats: &PlanStats,
    cases: &[Case],
    stage_json: serde_json::Map<String, Value>,
    gflops: &Gflops,
) -> Value {
    let cases_json: Vec<Value> = cases
        .iter()
        .map(|c| {
            let mut v = json!({"k": c.k, "default": c.default.json(), "gated": c.gated.json()});
            if !c.gated_gpu.wall.is_empty() {
                v["gated_gpu_driven"] = c.gated_gpu.json();
            }
            if !c.cascade.wall.is_empty() {
                v["cascade"] = c.cascade.json();
                v["cascade_dispatched"] = json!(c.cascade_dispatched);
            }
            if let Some((d, g)) = &c.stream {
                v["stream"] = json!({
                    "default": d.json(),
                    "gated_gpu_driven": g.json(),
                    "batch_frames_per_s": {"default": super::bench::batch_fps(&c.default), "gated_gpu_driven": super::bench::batch_fps(&c.gated_gpu)},
                });
            }
            v
        })
        .collect();
    json!({
        "adapter": s.adapter,
        "feature_maps": format!("{:?}", stats.maps).to_lowercase(),
        "forced_gate": s.forced,
        "runs": s.runs,
        "frames": s.pool.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "fma_peak_gflops": s.peak,
        "macs_per_frame": stats.macs,
        "whole_network_gflops": gflops.whole,
        "whole_network_gflops_all_cases": gflops.all_cases,
        "stages": stage_json,
        "cases": cases_json,
    })
}
