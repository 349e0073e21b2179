#!/usr/bin/env bash
# The test command of the README: sets up a Vulkan adapter if needed, then runs every test
# (shader validation, kernels vs f64 references, end to end vs torchvision goldens, gating,
# demo, reliability) on it.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup-vulkan.sh
# Release: the f64 references of the kernel tests run ~7x faster, and the build is shared
# with the demo and the benchmark.
exec cargo test --locked --release "$@"
