#!/usr/bin/env bash
# The test command of the README: sets up a Vulkan adapter if needed, then runs every test
# (shader validation, kernels vs f64 references, end to end vs torchvision goldens, gating,
# demo, reliability, the Python package) on it.
#
# Without arguments: builds every target once, runs each test target on its own (cargo's usual
# output, "test result:" lines included) and ends with a table of each target's time, so a
# change sees what it costs; fails after the last target if any failed. With arguments: one
# `cargo test --locked --release ARGS` (e.g. `--test kernels pointwise`).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup-vulkan.sh
# lavapipe keeps compiled pipelines in Mesa's shader cache, so a pipeline built again (by each
# detector the tests build, by each CLI run) loads instead of going through LLVM. A cache in the
# target dir works where HOME is not writable; a clean clone starts it cold.
target_dir="${CARGO_TARGET_DIR:-target}"
case "$target_dir" in /*) ;; *) target_dir="$PWD/$target_dir" ;; esac
export MESA_SHADER_CACHE_DIR="${MESA_SHADER_CACHE_DIR:-$target_dir/mesa-shader-cache}"
# Release: the f64 references of the kernel tests run ~7x faster, and the build is shared
# with the demo and the benchmark.
if [ "$#" -gt 0 ]; then
  exec cargo test --locked --release "$@"
fi

now() { date +%s%N; }
names=()
times=()
results=()
record() { # name, start (ns), exit status
  names+=("$1")
  times+=("$(( ($(now) - $2) / 1000000 ))")
  if [ "$3" -eq 0 ]; then results+=("ok"); else results+=("FAILED ($3)"); fi
}

start=$(now)
rc=0
cargo test --locked --release --no-run || rc=$?
record "build (--no-run)" "$start" "$rc"
failed=$rc
if [ "$rc" -eq 0 ]; then
  # The targets `cargo test` runs: unit tests, each integration test, doc tests.
  targets=("--lib")
  for f in tests/*.rs tests/*/main.rs; do
    [ -e "$f" ] || continue
    case "$f" in
      */main.rs) targets+=("--test $(basename "$(dirname "$f")")") ;;
      *) targets+=("--test $(basename "$f" .rs)") ;;
    esac
  done
  targets+=("--doc")
  for t in "${targets[@]}"; do
    start=$(now)
    rc=0
    # shellcheck disable=SC2086 # "--test NAME" is two words
    cargo test --locked --release $t || rc=$?
    record "$t" "$start" "$rc"
    [ "$rc" -eq 0 ] || failed=1
  done
  # The Python package (python/): built against the same target/, then its pytest tests.
  start=$(now)
  rc=0
  bash tools/test_python.sh || rc=$?
  record "python (pytest)" "$start" "$rc"
  [ "$rc" -eq 0 ] || failed=1
fi

secs() { printf '%d.%d' "$(($1 / 1000))" "$(($1 % 1000 / 100))"; }
total=0
echo
echo "test times (wall clock, this host):"
for i in "${!names[@]}"; do
  printf '  %-28s %8s s  %s\n' "${names[$i]}" "$(secs "${times[$i]}")" "${results[$i]}"
  total=$((total + times[i]))
done
printf '  %-28s %8s s\n' "total" "$(secs "$total")"
exit "$failed"
