//! Long runs through one `Detector` (issue 7): resident memory and live GPU allocations stay
//! flat after warm-up (within 5 %), and the same input gives bit-identical output every time.
//!
//! GPU memory is measured with wgpu's allocator report (`Device::generate_allocator_report`,
//! no cargo feature needed): the number of live sub-allocations (every buffer is one), memory
//! blocks and reserved bytes. Resident memory is `VmRSS` from `/proc/self/status`.
//!
//! `soak_ci` runs in the normal suite; `soak_long` is the full run (`#[ignore]`, 10,000
//! frames unless `GATED_SSD_SOAK_FRAMES` says otherwise):
//!
//! ```sh
//! GATED_SSD_SOAK_LOG=soak.log cargo test --test reliability_longrun -- --ignored soak_long --nocapture
//! ```
//!
//! Each test is alone in this binary so the process's memory is the detector's.

mod common;

use std::io::Write;
use std::time::Instant;

use common::ctx;
use gated_ssd::{Detector, DetectorOptions, Frame, GateMode};

#[derive(Debug, Clone, Copy)]
struct Sample {
    frames: usize,
    secs: f64,
    rss_kib: u64,
    /// Live GPU sub-allocations, memory blocks and reserved bytes (None when the backend
    /// gives no allocator report).
    gpu: Option<(usize, usize, u64)>,
}

fn rss_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("/proc/self/status");
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("VmRSS in /proc/self/status")
}

fn gpu_memory(det: &Detector) -> Option<(usize, usize, u64)> {
    det.context()
        .device()
        .generate_allocator_report()
        .map(|r| (r.allocations.len(), r.blocks.len(), r.total_reserved_bytes))
}

/// Six inputs of mixed sizes and colour types: the five fixture images and a 1280x720
/// gradient.
fn inputs() -> Vec<image::DynamicImage> {
    let dir = common::fixtures().join("images");
    let mut v: Vec<image::DynamicImage> =
        ["gray_64x48.png", "rgb_257x411.png", "rgb_300x300.png", "rgb_640x480.png", "rgba_120x90.png"]
            .iter()
            .map(|n| common::load_image(&dir.join(n)))
            .collect();
    v.push(image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(1280, 720, |x, y| {
        image::Rgb([(x % 256) as u8, (y % 256) as u8, ((x + y) / 8 % 256) as u8])
    })));
    v
}

fn frames_of(r: Vec<gated_ssd::Result<Frame>>) -> Vec<Frame> {
    r.into_iter().map(|f| f.expect("frame")).collect()
}

/// Bit-level equality (f32 `==` would call two NaNs different and 0.0 equal to -0.0).
fn same_bits(a: &[Frame], b: &[Frame]) -> bool {
    let bits = |f: &Frame| {
        let mut v: Vec<u32> = f.gate_logits.iter().flatten().map(|x| x.to_bits()).collect();
        v.extend(f.gate_prob.map(f32::to_bits));
        v.push(f.dispatched as u32);
        for d in &f.detections {
            v.extend(d.bbox.iter().map(|x| x.to_bits()));
            v.push(d.score.to_bits());
            v.push(d.class_id as u32);
        }
        v
    };
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| bits(x) == bits(y) && x.detections.len() == y.detections.len())
}

struct Log(Option<std::fs::File>);

impl Log {
    fn line(&mut self, s: &str) {
        eprintln!("{s}");
        if let Some(f) = &mut self.0 {
            let _ = writeln!(f, "{s}");
            let _ = f.flush();
        }
    }
}

/// Run `total` frames (rounded up to whole batches) through one gated detector, checking
/// every batch's output against the first and sampling memory every `every` batches.
fn soak(total: usize, warmup_batches: usize, every: usize, gpu_gate: bool) {
    let mut log = Log(std::env::var_os("GATED_SSD_SOAK_LOG").map(|p| std::fs::File::create(p).expect("soak log")));
    let images = inputs();
    let mut det = Detector::from_bytes(
        ctx(),
        common::synth_weights("efficientnet_b0"),
        "synth-b0",
        DetectorOptions {
            gate: GateMode::Gated,
            gpu_gate: Some(gpu_gate),
            max_batch: images.len() as u32,
            ..Default::default()
        },
    )
    .expect("synth weights load");
    assert_eq!(det.max_batch() as usize, images.len(), "one call is one batch");
    log.line(&format!(
        "adapter: {}; gate decided on the {}",
        det.context().report(),
        if gpu_gate { "GPU" } else { "host" }
    ));

    // Threshold between the two highest gate probabilities: one frame in six goes through
    // extras, heads and post-processing, the others stop after the gate.
    det.set_gate_threshold(0.0).unwrap();
    let probe = frames_of(det.detect(&images).expect("probe"));
    let mut probs: Vec<f32> = probe.iter().map(|f| f.gate_prob.expect("gated")).collect();
    probs.sort_by(f32::total_cmp);
    let (second, top) = (probs[probs.len() - 2], probs[probs.len() - 1]);
    assert!(top > second, "need distinct gate probabilities: {probs:?}");
    det.set_gate_threshold(0.5 * (second + top)).unwrap();

    let reference = frames_of(det.detect(&images).expect("reference"));
    let dispatched = reference.iter().filter(|f| f.dispatched).count();
    assert_eq!(dispatched, 1, "threshold {} dispatches {dispatched} of 6", det.gate_threshold());
    assert!(reference.iter().any(|f| !f.detections.is_empty()), "the dispatched frame has detections to compare");

    let per = images.len();
    let batches = total.div_ceil(per).max(warmup_batches + 1);
    let t0 = Instant::now();
    let sample = |det: &Detector, frames: usize| Sample {
        frames,
        secs: t0.elapsed().as_secs_f64(),
        rss_kib: rss_kib(),
        gpu: gpu_memory(det),
    };
    let fmt = |s: &Sample| {
        let gpu = s.gpu.map_or("no allocator report".into(), |(a, b, r)| {
            format!("{a} GPU allocations in {b} blocks ({:.1} MiB reserved)", r as f64 / 1048576.0)
        });
        format!(
            "{:>6} frames {:>8.1} s ({:.2} frames/s)  RSS {:.1} MiB  {gpu}",
            s.frames,
            s.secs,
            s.frames as f64 / s.secs.max(1e-9),
            s.rss_kib as f64 / 1024.0
        )
    };
    let before = sample(&det, 0);
    log.line(&format!("start: {}", fmt(&before)));
    let mut base: Option<Sample> = None;
    let mut worst = (0f64, 0f64);
    for b in 0..batches {
        let out = frames_of(det.detect(&images).unwrap_or_else(|e| panic!("batch {b}: {e}")));
        assert!(same_bits(&out, &reference), "batch {b}: output differs from the first run");
        let done = (b + 1) * per;
        if b + 1 == warmup_batches {
            let s = sample(&det, done);
            log.line(&format!("after warm-up: {}", fmt(&s)));
            base = Some(s);
        } else if let Some(base) = base {
            if (b + 1 - warmup_batches).is_multiple_of(every) || b + 1 == batches {
                let s = sample(&det, done);
                let rss = s.rss_kib as f64 / base.rss_kib as f64 - 1.0;
                let allocs = match (s.gpu, base.gpu) {
                    (Some(g), Some(g0)) => g.0 as f64 / g0.0 as f64 - 1.0,
                    _ => 0.0,
                };
                worst = (worst.0.max(rss), worst.1.max(allocs));
                log.line(&format!("{}  (RSS {:+.2} %, allocations {:+.2} %)", fmt(&s), 100.0 * rss, 100.0 * allocs));
                assert!(rss <= 0.05, "resident memory grew {:.1} % after warm-up", 100.0 * rss);
                assert!(allocs <= 0.05, "live GPU allocations grew {:.1} % after warm-up", 100.0 * allocs);
                if let (Some(g), Some(g0)) = (s.gpu, base.gpu) {
                    assert!(g.2 as f64 <= 1.05 * g0.2 as f64, "reserved GPU memory grew: {g:?} vs {g0:?}");
                }
            }
        }
    }
    let end = sample(&det, batches * per);
    log.line(&format!(
        "done: {} batches, {} frames, {} dispatched per batch, identical output every batch; worst growth after \
         warm-up: RSS {:+.2} %, GPU allocations {:+.2} %",
        batches,
        batches * per,
        dispatched,
        100.0 * worst.0,
        100.0 * worst.1
    ));
    log.line(&format!("end: {}", fmt(&end)));
    if det.context().report().backend == "Vulkan" {
        assert!(end.gpu.is_some(), "Vulkan gives an allocator report; the GPU check must not be silently off");
    }
}

/// CI-sized: 60 frames (10 batches of 6) with the gate decided on the host, then 60 with the
/// GPU-driven gate (`DetectorOptions::gpu_gate`); the backbone runs for every frame, gated or
/// not. The plan holds a few dozen GPU allocations (24 at the time of writing): one buffer
/// leaked per batch shows as 8 more after warm-up, far past the 5 % allowed.
#[test]
fn soak_ci() {
    soak(60, 2, 2, false);
    soak(60, 2, 2, true);
}

/// The full run: 10,000 frames (or `GATED_SSD_SOAK_FRAMES`), sampled every 50 batches; the
/// GPU-driven gate with `GATED_SSD_SOAK_GPU_GATE=1`.
#[test]
#[ignore = "long: 10,000 frames, over an hour on lavapipe with 2 cores; see docs/RELIABILITY.md"]
fn soak_long() {
    let frames = std::env::var("GATED_SSD_SOAK_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(10_000);
    let gpu_gate = std::env::var_os("GATED_SSD_SOAK_GPU_GATE").is_some_and(|v| v == "1");
    soak(frames, 5, 50, gpu_gate);
}
