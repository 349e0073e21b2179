//! `gated-ssd`: the command line of the gated SSD pedestrian detector.

mod cli;

const USAGE: &str = "\
gated-ssd — gated EfficientNet-B0 SSD300 pedestrian detector on the GPU (wgpu)

usage:
  gated-ssd detect [OPTIONS] IMAGE...   detect pedestrians (see `gated-ssd detect --help`)
  gated-ssd bench [OPTIONS]             the paper's Table I on this adapter (see --help)
  gated-ssd info [--weights FILE] [--ops] [--f16]
                                       adapter, model and execution plan

environment:
  GATED_SSD_BACKEND   vulkan | metal | dx12 | gl | all
  GATED_SSD_ADAPTER   substring of the adapter name to use
  GATED_SSD_F16       1: store feature maps as f16 (as --f16)";

fn main() {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (cmd, rest) = match argv.split_first() {
        Some((c, r)) => (c.as_str(), r),
        None => {
            eprintln!("{USAGE}");
            std::process::exit(2);
        }
    };
    let result = match cmd {
        "detect" => cli::detect::run(rest),
        "bench" => cli::bench::run(rest),
        "info" => cli::info(rest),
        "-h" | "--help" | "help" => {
            println!("{USAGE}");
            Ok(0)
        }
        other => Err(format!("unknown command {other:?}\n\n{USAGE}")),
    };
    match result {
        Ok(code) => std::process::exit(code),
        Err(msg) => {
            eprintln!("error: {msg}");
            std::process::exit(2);
        }
    }
}
