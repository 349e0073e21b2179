#!/usr/bin/env bash
# The test command of the README: sets up a Vulkan adapter if needed, then runs every test
# (shader validation, kernels vs f64 references, end to end vs torchvision goldens, gating,
# demo, reliability, the Python package) on it.
#
# Without arguments: builds every target once, runs each test target on its own (cargo's usual
# output, "test result:" lines included; tests/kernels.rs beside the others) and ends with a
# table of each target's time, so a change sees what it costs; fails after the last target if
# any failed. With arguments: one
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

run_start=$(now)
start=$run_start
rc=0
build_log="$target_dir/test-build.log"
mkdir -p "$target_dir"
cargo test --locked --release --no-run 2>&1 | tee "$build_log" || rc=$?
record "build (--no-run)" "$start" "$rc"
failed=$rc
if [ "$rc" -eq 0 ]; then
  # tests/kernels.rs, the longest target, keeps about one and a half cores busy (each check
  # compiles one pipeline on one thread, then waits for the GPU queue): it runs beside the
  # other targets, its binary started directly (cargo would hold the build lock), its output
  # kept and printed when it ends.
  kernels_bin=$(sed -n 's/.*Executable tests\/kernels\.rs (\(.*\))$/\1/p' "$build_log")
  [ -n "$kernels_bin" ] || { echo "tools/test.sh: no tests/kernels.rs binary in the build output" >&2; exit 1; }
  kernels_log="$target_dir/test-kernels.log"
  kernels_start=$(now)
  "$kernels_bin" >"$kernels_log" 2>&1 &
  kernels_pid=$!
  # The targets `cargo test` runs: unit tests, each integration test, doc tests.
  targets=("--lib")
  for f in tests/*.rs tests/*/main.rs; do
    [ -e "$f" ] || continue
    case "$f" in
      tests/kernels.rs) ;;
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
  rc=0
  wait "$kernels_pid" || rc=$?
  echo "     Running tests/kernels.rs ($kernels_bin), beside the targets above"
  cat "$kernels_log"
  record "--test kernels (beside)" "$kernels_start" "$rc"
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
printf '  %-28s %8s s  (the targets one after another)\n' "sum" "$(secs "$total")"
printf '  %-28s %8s s\n' "total (wall)" "$(secs "$(( ($(now) - run_start) / 1000000 ))")"
exit "$failed"
