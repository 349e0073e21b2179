#!/usr/bin/env bash
# The figures of docs/PERFORMANCE.md in one run on one machine: the engine's Table I
# (real frames classified by the shipped gate), the same protocol with forced gate decisions
# for the ONNX Runtime ratio, f16 storage of feature maps on k = 0 and 6, then ONNX Runtime CPU
# on the same cases.
#
#   bash tools/bench/run_all.sh [RUNS]        # RUNS batches of six per case (default 50)
#
# Writes out/bench/{table.md,gain.png,bench.json,bench_forced.json,bench_forced_f16.json,
# onnx_anchor.json,ratio.txt}.
set -euo pipefail
cd "$(dirname "$0")/../.."
RUNS="${1:-50}"
bash tools/setup-vulkan.sh
cargo build --locked --release --quiet
BIN=target/release/gated-ssd
mkdir -p out/bench
# Forced first, so the real-frame run's table.md and gain.png are the ones left in out/bench.
"$BIN" bench --forced --runs "$RUNS" --json out/bench/bench_forced.json --out out/bench/forced --no-peak
"$BIN" bench --forced --f16 --cases 0,6 --runs "$RUNS" --per-op --json out/bench/bench_forced_f16.json \
  --out out/bench/forced_f16 --no-peak
"$BIN" bench --runs "$RUNS" --per-op --json out/bench/bench.json --out out/bench
python3 tools/bench/onnx_anchor.py --runs "$RUNS" --json out/bench/onnx_anchor.json \
  --compare out/bench/bench_forced.json | tee out/bench/ratio.txt
