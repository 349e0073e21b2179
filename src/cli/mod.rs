//! The `gated-ssd` command line.

pub mod args;
pub mod bench;
pub mod detect;
pub mod fma_peak;

use std::path::PathBuf;

/// `weights/person.safetensors` in the working directory, else the one in this source tree.
pub fn default_weights() -> PathBuf {
    let local = PathBuf::from("weights/person.safetensors");
    if local.exists() {
        local
    } else {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("weights/person.safetensors")
    }
}

/// How the plan stores feature maps, in words (what was asked for and what the adapter allowed).
pub fn storage_line(s: &gated_ssd::PlanStats) -> String {
    match (s.maps, s.f16_requested) {
        (gated_ssd::kernels::Dtype::F16, _) => {
            // The packed kernels (pointwise_sgh, depthwise_sgh_*) move 8 f16 channels per access.
            let packed = s.ops.iter().filter(|o| o.shader.contains("_sgh")).count();
            let of = s.ops.len();
            format!("feature maps: f16 storage, f32 arithmetic ({packed} of {of} launches on packed f16 kernels)")
        }
        (_, true) => "feature maps: f32 (f16 storage asked for, the adapter lacks shader-f16 or f16 packing)".into(),
        _ => "feature maps: f32".into(),
    }
}

/// `gated-ssd info [--ops] [--f16]`: what the GPU context chose, what the weights and plan look like,
/// and with `--ops` every launch with its kernel, block and selection rule, and the buffer it writes.
pub fn info(argv: &[String]) -> Result<i32, String> {
    let a = args::Args::parse(argv, &["weights"], &["ops", "f16"])?;
    let ctx = gated_ssd::GpuContext::new().map_err(|e| e.to_string())?;
    let r = ctx.report();
    println!("adapter: {r}");
    for o in &r.others {
        println!("  also found: {o}");
    }
    let weights = a.value("weights").map(PathBuf::from).unwrap_or_else(default_weights);
    let opts = gated_ssd::DetectorOptions { f16_storage: a.flag("f16").then_some(true), ..Default::default() };
    let det = gated_ssd::Detector::from_path(ctx, &weights, opts).map_err(|e| e.to_string())?;
    let i = det.info();
    println!("weights: {}", weights.display());
    println!(
        "  arch {}, classes [{}], gate width {}, gate threshold {}",
        i.arch,
        i.classes.join(", "),
        i.gate_width,
        det.gate_threshold()
    );
    for (k, v) in &i.metadata {
        if !matches!(k.as_str(), "arch" | "classes") {
            println!("  {k}: {v}");
        }
    }
    for n in &i.notes {
        println!("  note: {n}");
    }
    let s = det.plan_stats();
    println!(
        "plan: {} kernels, max batch {}, {} pipelines, {} arena buffers ({:.1} MiB), weights {:.1} MiB",
        s.kernels.map_or("?".to_string(), |k| format!("{k:?}")),
        s.max_batch,
        s.pipelines,
        s.arena_buffers,
        s.arena_bytes as f64 / 1048576.0,
        s.weight_bytes as f64 / 1048576.0
    );
    println!("  {}", storage_line(s));
    for (stage, n) in &s.dispatches {
        println!(
            "  {stage:<13} {n:>3} dispatches, {:>7.1} MMAC per frame",
            s.macs.get(stage).copied().unwrap_or(0) as f64 / 1e6
        );
    }
    if a.flag("ops") {
        let (family, why) = det.kernel_family();
        println!("\nkernels: {family:?} ({why}); per launch: stage, layer, shader, block, rule");
        for c in det.kernel_choices() {
            println!("  {c}");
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
    Ok(0)
}
