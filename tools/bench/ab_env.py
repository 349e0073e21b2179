#!/usr/bin/env python3
"""Whole-batch A/B of two engine settings in one binary: runs `gated-ssd bench --forced` under
setting A, then B, alternately for several rounds, and prints per round the ratios B / A of the
GPU medians (default and gated path per case, and the backbone stage).

Batch times on a shared 2-vCPU host spread by 10-25 %, and the host drifts over minutes, so
only settings measured alternately in the same hour are compared; one-thread runs
(`--threads 1`, LP_NUM_THREADS=1 for llvmpipe) spread less than two-thread ones.

    python3 tools/bench/ab_env.py GATED_SSD_FUSE=0 GATED_SSD_FUSE=1 --rounds 3 --threads 1 \
        --out out/ab_fuse
    # a setting is environment assignments joined by '+', e.g. GATED_SSD_F16=1+GATED_SSD_FUSE=0

Writes OUT/{a,b}_r{N}.json and .txt (each bench run's JSON and report) and OUT/summary.txt.
Needs a release build (`cargo build --release`).
"""
import argparse
import json
import os
import subprocess
import sys

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def parse_setting(text):
    env = {}
    for kv in text.split("+"):
        if "=" not in kv:
            sys.exit(f"{kv!r}: expected NAME=VALUE (settings are assignments joined by '+')")
        k, v = kv.split("=", 1)
        env[k] = v
    return env


def medians(path):
    d = json.load(open(path))
    cases = {c["k"]: (c["default"]["gpu_ms"]["median"], c["gated"]["gpu_ms"]["median"]) for c in d["cases"]}
    return cases, d["stages"]["gpu.backbone"]["default_ms"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", help="setting A (the baseline)")
    ap.add_argument("b", help="setting B")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--runs", type=int, default=10, help="batches of six per case and run")
    ap.add_argument("--cases", default="0,6")
    ap.add_argument("--threads", type=int, help="LP_NUM_THREADS for llvmpipe (default: its own)")
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "ab"))
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "gated-ssd"))
    args = ap.parse_args()
    if not os.path.exists(args.bin):
        sys.exit(f"{args.bin} not found: run `cargo build --release` first")
    settings = {"a": parse_setting(args.a), "b": parse_setting(args.b)}
    os.makedirs(args.out, exist_ok=True)
    lines = [f"A = {args.a}", f"B = {args.b}",
             f"{args.rounds} rounds of `bench --forced --cases {args.cases} --runs {args.runs} --no-peak`"
             + (f", LP_NUM_THREADS={args.threads}" if args.threads else ""),
             "GPU medians, B / A:"]
    print("\n".join(lines), flush=True)
    for r in range(1, args.rounds + 1):
        for name in ("a", "b"):
            env = dict(os.environ)
            for k in {k for s in settings.values() for k in s}:
                env.pop(k, None)  # a variable only one setting assigns must not leak into the other
            env.update(settings[name])
            if args.threads:
                env["LP_NUM_THREADS"] = str(args.threads)
            base = os.path.join(args.out, f"{name}_r{r}")
            cmd = [args.bin, "bench", "--forced", "--cases", args.cases, "--runs", str(args.runs), "--no-peak",
                   "--json", base + ".json", "--out", os.path.join(args.out, "report")]
            print(f"round {r}/{args.rounds}, setting {name.upper()} ...", file=sys.stderr, flush=True)
            with open(base + ".txt", "w") as log:
                if subprocess.run(cmd, env=env, stdout=log, stderr=subprocess.STDOUT).returncode != 0:
                    sys.exit(f"bench failed under setting {name.upper()}: see {base}.txt")
        (ca, ba), (cb, bb) = medians(os.path.join(args.out, f"a_r{r}.json")), medians(os.path.join(args.out, f"b_r{r}.json"))
        for k in sorted(ca):
            line = (f"round {r} k={k}: default {ca[k][0]:.1f} -> {cb[k][0]:.1f} ({cb[k][0] / ca[k][0]:.3f}), "
                    f"gated {ca[k][1]:.1f} -> {cb[k][1]:.1f} ({cb[k][1] / ca[k][1]:.3f})")
            lines.append(line)
            print(line, flush=True)
        line = f"round {r} backbone stage (default path): {ba:.1f} -> {bb:.1f} ({bb / ba:.3f})"
        lines.append(line)
        print(line, flush=True)
    with open(os.path.join(args.out, "summary.txt"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {os.path.join(args.out, 'summary.txt')}")


if __name__ == "__main__":
    main()
