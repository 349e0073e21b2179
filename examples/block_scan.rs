//! Per-launch times of every convolution under several kernel settings, to choose block sizes.
//!
//! Each argument is one setting: environment assignments joined by `+`, e.g.
//!
//! ```sh
//! cargo run --release --example block_scan -- GATED_SSD_RB=8,2 GATED_SSD_RB=8,8
//! cargo run --release --example block_scan -- GATED_SSD_DW_RX=4+GATED_SSD_DW_SG=0 GATED_SSD_DW_RX=8
//! ```
//!
//! Settings are interleaved over 3 repetitions on the six demo frames, and every launch keeps
//! its minimum over repetitions and two profiles each, so that a busy host's spikes drop out.
//! Prints one row per launch (shape, ms per setting, the fastest) and the sums.

use std::collections::HashMap;
use std::time::Instant;

use gated_ssd::kernels::{Dtype, Kernel, KernelProfile, Selector, Tuning};
use gated_ssd::{Detector, DetectorOptions};

const WEIGHTS: &str = "weights/person.safetensors";

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let settings: Vec<String> = std::env::args().skip(1).collect();
    if settings.is_empty() {
        return Err("give one or more settings, e.g. GATED_SSD_RB=8,2 GATED_SSD_RB=8,8".into());
    }
    // Each setting is parsed as the environment would be, over the environment the scan was
    // started with (a variable one setting assigns does not leak into the next).
    let tunings: Vec<Tuning> = settings.iter().map(|s| tuning(s)).collect::<Result<_, _>>()?;
    let ctx = gated_ssd::GpuContext::new()?;
    let wf = gated_ssd::weights::WeightFile::open(WEIGHTS.as_ref())?;
    let shapes = launch_shapes(&wf)?;
    let frames: Vec<image::DynamicImage> =
        (0..6).map(|i| image::open(format!("examples/six_cam/frames/cam{i}.jpg"))).collect::<Result<_, _>>()?;
    let mut best: HashMap<(String, usize), f64> = HashMap::new();
    let mut order = Vec::new();
    for rep in 0..3 {
        for (si, setting) in settings.iter().enumerate() {
            let t = Instant::now();
            let opts = DetectorOptions { tuning: Some(tunings[si].clone()), ..Default::default() };
            let det = Detector::from_path(ctx.clone(), WEIGHTS, opts)?;
            let load_s = t.elapsed().as_secs_f64();
            let (a, b) = (det.profile_ops(&frames)?, det.profile_ops(&frames)?);
            let mut sum = 0.0;
            for (x, y) in a.iter().zip(&b) {
                let ms = x.ms.min(y.ms);
                sum += ms;
                if rep == 0 && !order.contains(&x.name) {
                    order.push(x.name.clone());
                }
                let e = best.entry((x.name.clone(), si)).or_insert(f64::MAX);
                *e = e.min(ms);
            }
            eprintln!("rep {rep} {setting}: load {load_s:.1} s, all launches {sum:.1} ms");
        }
    }
    report(&settings, &order, &shapes, &best);
    Ok(())
}

/// A setting's tuning: its `NAME=VALUE` assignments joined by `+`, over the environment.
fn tuning(setting: &str) -> Result<Tuning, Box<dyn std::error::Error>> {
    let mut assigned = HashMap::new();
    for kv in setting.split('+') {
        let (k, v) = kv.split_once('=').ok_or_else(|| format!("{kv}: expected NAME=VALUE"))?;
        assigned.insert(k.to_string(), v.to_string());
    }
    Ok(Tuning::from_vars(|name| assigned.get(name).cloned().or_else(|| std::env::var(name).ok()))?)
}

/// The shape of every launch any setting can have, by name: the fused blocks run as two
/// launches with fusion off.
fn launch_shapes(wf: &gated_ssd::weights::WeightFile) -> Result<HashMap<String, String>, Box<dyn std::error::Error>> {
    let sg = KernelProfile::RegisterBlockedSubgroup;
    let graph = gated_ssd::model::build_stored(wf, sg, Dtype::F32)?;
    let unfused = Selector::new(sg, Tuning { fuse: false, ..Tuning::default() }, true);
    let unfused = gated_ssd::model::build_for(wf, &unfused, Dtype::F32)?;
    Ok(graph
        .ops
        .iter()
        .chain(&unfused.ops)
        .filter_map(|op| {
            let s = match &op.kernel {
                Kernel::Pointwise(p) => format!("1x1 m{} k{} n{}", p.m, p.k, p.n),
                Kernel::Conv2d(p) => format!("{}x{}/{} {}->{} {}x{}", p.kh, p.kw, p.stride, p.ci, p.co, p.ho, p.wo),
                Kernel::Depthwise(p) => format!("dw{}/{} c{} {}x{}", p.ks, p.stride, p.c, p.ho, p.wo),
                Kernel::ExpandDepthwise(p) => {
                    format!("1x1+dw{}/{} k{} c{} {}x{}", p.ks(), p.stride(), p.k, p.c, p.ho, p.wo)
                }
                Kernel::DepthwiseProject(p) => format!("dw3/1+1x1 c{} n{} {}x{}", p.c, p.n, p.h, p.w),
                _ => return None,
            };
            Some((op.name.clone(), s))
        })
        .collect())
}

/// One row per convolution launch: its best time under each setting and the fastest, then
/// the sums.
fn report(
    settings: &[String],
    order: &[String],
    shapes: &HashMap<String, String>,
    best: &HashMap<(String, usize), f64>,
) {
    // A launch that a setting does not have (a fused block's two launches, or the fused one)
    // shows "-" there and counts nothing in that setting's sum.
    let mut sums = vec![0.0; settings.len()];
    for name in order {
        let Some(shape) = shapes.get(name) else { continue };
        let row: Vec<Option<f64>> = (0..settings.len()).map(|si| best.get(&(name.clone(), si)).copied()).collect();
        for (s, r) in sums.iter_mut().zip(&row) {
            *s += r.unwrap_or(0.0);
        }
        let cells: Vec<String> =
            row.iter().map(|r| r.map_or_else(|| format!("{:>7}", "-"), |r| format!("{r:7.2}"))).collect();
        // The fastest setting, where every setting has the launch.
        let fastest = row
            .iter()
            .copied()
            .collect::<Option<Vec<f64>>>()
            .and_then(|all| (0..all.len()).min_by(|&a, &b| all[a].total_cmp(&all[b])))
            .map_or_else(String::new, |f| format!("  fastest: {}", settings[f]));
        println!("{name:42} {shape:32} {}{fastest}", cells.join(" "));
    }
    for (setting, s) in settings.iter().zip(&sums) {
        println!("sum over convolutions, {setting}: {s:.1} ms");
    }
}
