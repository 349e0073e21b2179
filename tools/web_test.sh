#!/usr/bin/env bash
# The page in a real browser (headless Chromium, SwiftShader WebGPU): builds the page
# (tools/web.sh), runs the native CLI on the six shipped frames for reference, serves web/ on
# 127.0.0.1, and runs web/test.mjs (puppeteer-core): the six frames against the CLI's JSON,
# a broken image, a broken weights file, and a screenshot (`--screenshot FILE`, e.g.
# docs/img/web.png). Prints the time of every step.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
SHOT=""
while [ $# -gt 0 ]; do
  case "$1" in
    --screenshot) SHOT=$(realpath -m "$2"); shift ;;
    -h|--help) sed -n '2,7p' "$0"; exit 0 ;;
    *) echo "web_test.sh: unknown option $1" >&2; exit 2 ;;
  esac
  shift
done
step() { STEP_NAME=$1; STEP_T0=$EPOCHREALTIME; }
done_step() { awk -v n="$STEP_NAME" -v a="$STEP_T0" -v b="$EPOCHREALTIME" 'BEGIN { printf "web_test.sh: %-20s %6.1f s\n", n, b - a }'; }
WORK=$(mktemp -d)
SERVER=""
cleanup() { [ -n "$SERVER" ] && kill "$SERVER" 2>/dev/null; rm -rf "$WORK"; }
trap cleanup EXIT

bash tools/web.sh

step "browser install"
if [ ! -x /usr/bin/chromium ]; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi
[ -d web/node_modules/puppeteer-core ] || (cd web && npm ci --no-audit --no-fund --silent)
done_step

step "native reference"
bash tools/setup-vulkan.sh
export MESA_SHADER_CACHE_DIR=${MESA_SHADER_CACHE_DIR:-$ROOT/target/mesa-shader-cache}
nice -n 10 cargo build --locked --release --quiet --bin gated-ssd
FRAMES=(examples/six_cam/frames/cam{0..5}.jpg)
target/release/gated-ssd detect "${FRAMES[@]}" --weights weights/person.safetensors --json "$WORK/native.json" --quiet
done_step

# What the page must refuse: an "image" that is text, and a weights file whose header is garbage.
cp examples/six_cam/frames/cam0.jpg "$WORK/cam0.jpg"
echo "not an image" > "$WORK/broken.jpg"
printf '\x10\x00\x00\x00\x00\x00\x00\x00{"not": "safetensors"' > "$WORK/broken.safetensors"

PORT=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
python3 -m http.server "$PORT" --bind 127.0.0.1 --directory web >"$WORK/server.log" 2>&1 &
SERVER=$!
for _ in $(seq 50); do
  python3 -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:$PORT/')" 2>/dev/null && break
  sleep 0.1
done

step "browser run"
node web/test.mjs "http://127.0.0.1:$PORT/index.html" "$WORK/native.json" "$WORK" $SHOT
done_step
