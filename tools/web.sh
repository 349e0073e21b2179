#!/usr/bin/env bash
# Build the browser page: install what is missing (Debian's wasm-capable Rust, lld, the
# wasm-bindgen CLI), build the library for wasm32 with feature `web`, and write the JS glue
# and .wasm into web/pkg/ (git-ignored). `--serve [PORT]` then serves web/ on 127.0.0.1.
#
# Why Debian's toolchain: the rustup toolchain here has no wasm32 standard library and its
# targets cannot be downloaded; `rust-web-src` has std's source, so `-Z build-std` (allowed by
# RUSTC_BOOTSTRAP) builds it. rustc's own `rust-lld` is a broken link in that package, hence
# the explicit wasm-ld. Each step prints its time.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
SERVE=""
PORT=8931
while [ $# -gt 0 ]; do
  case "$1" in
    --serve) SERVE=1; if [ "${2:-}" != "" ] && [ "${2#-}" = "$2" ]; then PORT=$2; shift; fi ;;
    -h|--help) sed -n '2,8p' "$0"; exit 0 ;;
    *) echo "web.sh: unknown option $1" >&2; exit 2 ;;
  esac
  shift
done

# The wasm-bindgen crate pinned in Cargo.toml; the CLI must be the same version.
BINDGEN_VERSION=$(sed -n 's/^wasm-bindgen = { version = "=\([0-9.]*\)".*/\1/p' Cargo.toml)
[ -n "$BINDGEN_VERSION" ] || { echo "web.sh: no pinned wasm-bindgen version in Cargo.toml" >&2; exit 1; }
WASM_LD=$(ls /usr/bin/wasm-ld-* 2>/dev/null | sort -V | tail -1 || true)
BINDGEN=${CARGO_HOME:-$HOME/.cargo}/bin/wasm-bindgen

step() { STEP_NAME=$1; STEP_T0=$EPOCHREALTIME; }
done_step() { awk -v n="$STEP_NAME" -v a="$STEP_T0" -v b="$EPOCHREALTIME" 'BEGIN { printf "web.sh: %-18s %6.1f s\n", n, b - a }'; }

step "toolchain install"
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
if [ ! -x /usr/bin/rustc ] || [ ! -x /usr/bin/cargo ] || [ ! -d /usr/lib/rustlib/src/rust/library ] || [ -z "$WASM_LD" ]; then
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq rustc-web cargo-web rust-web-src lld >/dev/null
  WASM_LD=$(ls /usr/bin/wasm-ld-* | sort -V | tail -1)
fi
if ! { [ -x "$BINDGEN" ] && "$BINDGEN" --version | grep -q " $BINDGEN_VERSION\$"; }; then
  cargo install --quiet wasm-bindgen-cli --version "=$BINDGEN_VERSION"
fi
done_step

step "wasm build"
# Its own target dir: other RUSTFLAGS and another compiler would rebuild the native target/.
RUSTC=/usr/bin/rustc RUSTC_BOOTSTRAP=1 RUSTFLAGS="-C linker=$WASM_LD" CARGO_TARGET_DIR="$ROOT/target/web" \
  nice -n 10 /usr/bin/cargo rustc --locked --release -p gated-ssd --lib --features web \
  --target wasm32-unknown-unknown -Z build-std=std,panic_abort --crate-type cdylib
done_step

step "wasm-bindgen"
rm -rf web/pkg
"$BINDGEN" --target web --out-dir web/pkg --no-typescript \
  target/web/wasm32-unknown-unknown/release/gated_ssd.wasm
# What the page runs by default: the shipped weights and the six-camera demo's frames.
mkdir -p web/pkg/frames
cp weights/person.safetensors web/pkg/
cp examples/six_cam/frames/cam[0-5].jpg web/pkg/frames/
done_step
ls -l web/pkg/*.wasm | awk '{printf "web.sh: %s is %.1f MB\n", $NF, $5 / 1e6}'

if [ -n "$SERVE" ]; then
  echo "web.sh: serving web/ on http://127.0.0.1:$PORT/ (Ctrl-C stops)"
  exec python3 -m http.server "$PORT" --bind 127.0.0.1 --directory web
fi
