//! `gated-ssd`: the command line of the gated SSD pedestrian detector.

mod cli;

use clap::Parser;

fn main() {
    // clap prints usage errors as `error: ...` and exits with status 2, help and --version
    // with status 0.
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(code) => std::process::exit(code),
        Err(msg) => {
            eprintln!("error: {msg}");
            std::process::exit(2);
        }
    }
}
