//! `gated-ssd info`: what the GPU context chose, what the weights and plan look like, how long
//! loading took, and with `--ops` every launch with the buffer it writes, its kernel and block, and why.

use std::path::PathBuf;
use std::time::Instant;

use gated_ssd::{Detector, DetectorOptions, GpuContext, PlanStats};

#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// safetensors weights (default: found as `gated-ssd --help` describes)
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// List every kernel launch: the buffer it writes, its kernel, block and the rule that chose it.
    #[arg(long)]
    pub ops: bool,
    /// Store feature maps as f16 (where the adapter has shader-f16).
    #[arg(long)]
    pub f16: bool,
}

pub fn run(a: &InfoArgs) -> Result<i32, String> {
    let start = Instant::now();
    let weights = super::weights_path(a.weights.as_deref())?;
    let ctx = GpuContext::new().map_err(|e| e.to_string())?;
    let adapter_s = start.elapsed().as_secs_f64();
    let opts = DetectorOptions { f16_storage: a.f16.then_some(true), ..Default::default() };
    let det = Detector::from_path(ctx.clone(), &weights, opts).map_err(|e| e.to_string())?;
    let total_s = start.elapsed().as_secs_f64();
    let r = ctx.report();
    println!("adapter: {r}");
    for o in &r.others {
        println!("  also found: {o}");
    }
    println!("  pipeline cache: {}", ctx.pipeline_cache_state());
    let i = det.info();
    println!("weights: {}", weights.display());
    println!(
        "  arch {}, classes [{}], gate width {}, gate threshold {}, gate decided on the {}",
        i.arch,
        i.classes.join(", "),
        i.gate_width,
        det.gate_threshold(),
        if det.gpu_gate() { "GPU (indirect dispatch)" } else { "host (one readback)" }
    );
    match i.early_gate_width {
        Some(w) if det.has_early_gate() => {
            println!("  early gate width {w} on features.5, threshold {}", det.early_gate_threshold())
        }
        Some(w) => println!("  early gate width {w} on features.5: not used (early_gate off)"),
        None => {}
    }
    for (k, v) in &i.metadata {
        if !matches!(k.as_str(), "arch" | "classes") {
            println!("  {k}: {v}");
        }
    }
    for n in &i.notes {
        println!("  note: {n}");
    }
    print_plan(det.plan_stats(), a.ops);
    if a.ops {
        let (family, why) = det.kernel_family();
        println!("\nkernels: {family:?} ({why}); per launch: stage, layer, shader, block, rule");
        for c in det.kernel_choices() {
            println!("  {c}");
        }
    }
    println!(
        "ready in {total_s:.2} s (GPU context {adapter_s:.2} s, weights and pipelines {:.2} s)",
        total_s - adapter_s
    );
    Ok(0)
}

fn print_plan(s: &PlanStats, ops: bool) {
    println!(
        "plan: {} kernels, max batch {}, {} pipelines, {} arena buffers ({:.1} MiB), weights {:.1} MiB",
        s.kernels.map_or("?".to_string(), |k| format!("{k:?}")),
        s.max_batch,
        s.pipelines,
        s.arena_buffers,
        s.arena_bytes as f64 / 1048576.0,
        s.weight_bytes as f64 / 1048576.0
    );
    println!("  {}", super::storage_line(s));
    for (stage, n) in &s.dispatches {
        println!(
            "  {stage:<13} {n:>3} dispatches, {:>7.1} MMAC per frame",
            s.macs.get(stage).copied().unwrap_or(0) as f64 / 1e6
        );
    }
    if !ops {
        return;
    }
    println!("\n| # | stage | launch | shader | writes | buffer | floats/frame | MMAC/frame |\n|---|---|---|---|---|---|---|---|");
    for (i, o) in s.ops.iter().enumerate() {
        let writes = if o.output == o.name { "(same)".to_string() } else { o.output.clone() };
        println!(
            "| {i} | {} | {} | {} | {writes} | {} | {} | {:.1} |",
            o.stage,
            o.name,
            o.shader,
            o.buffer,
            o.floats_per_frame,
            o.macs_per_frame as f64 / 1e6
        );
    }
}
