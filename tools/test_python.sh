#!/usr/bin/env bash
# The Python package's tests: a venv in target/pyenv (reused between runs), maturin, numpy,
# pillow, pytest and safetensors from PyPI, the package built in place with
# `maturin develop --release` (sharing target/ and the engine build with `cargo test`), then
# pytest on python/tests.
# Any failure fails the script. Needs python3 with venv (installs python3-venv when missing).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup-vulkan.sh
if ! python3 -c "import ensurepip, venv" 2>/dev/null; then
  echo "test_python: python3 lacks venv; installing python3-venv" >&2
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq python3-venv >/dev/null
fi
VENV="$PWD/target/pyenv"
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check \
  "maturin>=1.9,<2" numpy pillow pytest safetensors
# The CLI whose JSON the tests reproduce, and the extension, both built with the engine's
# `testing` feature (it only adds the kernel test harness): the engine library is then the one
# `cargo test --release` builds, so after it these builds only link (without the feature, each
# would compile the engine once more).
cargo build --locked --release --bin gated-ssd --features testing
(cd python && VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH" maturin develop --release --locked -q --features gated-ssd/testing)
"$VENV/bin/pytest" -q python/tests "$@"
