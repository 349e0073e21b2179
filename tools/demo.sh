#!/usr/bin/env bash
# The demo command of the README: sets up a Vulkan adapter if needed, then runs the
# six-camera demo on its shipped frames and writes annotated PNGs to out/six_cam/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup-vulkan.sh
exec cargo run --locked --release --example six_cam -- "$@"
