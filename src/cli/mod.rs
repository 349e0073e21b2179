//! The `gated-ssd` command line: its clap definition and the subcommands.

pub mod bench;
pub mod bench_report;
pub mod detect;
pub mod fma_peak;
pub mod info;
pub mod progress;
pub mod sequence;

use std::path::{Path, PathBuf};

use clap::{Parser, Subcommand};

/// Gated EfficientNet-B0 SSD300 pedestrian detector on the GPU (wgpu).
#[derive(Parser, Debug)]
#[command(name = "gated-ssd", version, arg_required_else_help = true, after_help = ENVIRONMENT)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

const ENVIRONMENT: &str = "\
Environment:
  GATED_SSD_WEIGHTS          weights file used when --weights is not given
  GATED_SSD_BACKEND          vulkan | metal | dx12 | gl | all
  GATED_SSD_ADAPTER          substring of the adapter name to use
  GATED_SSD_F16              1: store feature maps as f16 (as --f16)
  GATED_SSD_PIPELINE_CACHE   0: do not read or write the persistent pipeline cache
  GATED_SSD_CACHE_DIR        folder of that cache (default $XDG_CACHE_HOME/gated-ssd or
                             ~/.cache/gated-ssd)

Without --weights the weights are found by this rule: GATED_SSD_WEIGHTS, then beside the
executable (person.safetensors, weights/person.safetensors, ../share/gated-ssd/person.safetensors),
then the checkout the binary was built from.";

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Detect pedestrians in image files.
    Detect(detect::DetectArgs),
    /// The paper's Table I (default vs gated SSD) on this adapter.
    Bench(bench::BenchArgs),
    /// The adapter, the model and its execution plan.
    Info(info::InfoArgs),
    /// Print a shell completion script (e.g. `gated-ssd completions bash > /etc/bash_completion.d/gated-ssd`).
    Completions {
        /// The shell to complete for.
        shell: clap_complete::Shell,
    },
}

/// Run the parsed command; `Ok` is the exit status, `Err` a message for `error: ...` (exit 2).
pub fn run(cli: Cli) -> Result<i32, String> {
    match cli.command {
        Command::Detect(a) => detect::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Info(a) => info::run(&a),
        Command::Completions { shell } => {
            let mut cmd = <Cli as clap::CommandFactory>::command();
            clap_complete::generate(shell, &mut cmd, "gated-ssd", &mut std::io::stdout());
            Ok(0)
        }
    }
}

/// The weights file: `explicit`, else found by [`gated_ssd::locate`]'s rule.
pub fn weights_path(explicit: Option<&Path>) -> Result<PathBuf, String> {
    gated_ssd::locate::weights(explicit, &[]).map_err(|e| format!("{e} (or pass --weights FILE)"))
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
