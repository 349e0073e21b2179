#!/usr/bin/env python3
"""Print the tables of docs/PERFORMANCE.md from the raw files of one `run_all.sh` run.

    python3 tools/bench/perf_tables.py [DIR]     # DIR: out/bench (default) or docs/perf

Reads bench.json, bench_forced.json, bench_forced_f16.json, onnx_anchor.json and table.md
(written by `bash tools/bench/run_all.sh`), and proc_stat.txt where it exists, so that a rerun
refills every table of the page by copy and paste, and no figure is typed by hand.
"""
import json
import re
import sys
from pathlib import Path

# The paper's gains (Table I, GTX 1070 and Jetson Xavier), k = 0..6: constants of the paper.
PAPER_GTX = ["−22.7", "−18.2", "−14.4", "−10.8", "−7.2", "−3.2", "+2.0"]
PAPER_XAVIER = ["−24.2", "−19.9", "−14.9", "−10.4", "−6.5", "−2.8", "+6.4"]
# What each kernel is, for the per-kernel table of the page.
KERNEL_NOTES = {
    "pointwise_sg": "1×1 GEMM, subgroup-shared weights",
    "conv2d_sg_v4": "stem, extras, fused heads: implicit GEMM",
    "dw_project_k3s1": "fused depthwise + projection",
    "expand_dw_k3s2_i16": "fused expand + depthwise",
    "expand_dw_k5s2_i24": "fused expand + depthwise",
}


def load(d, name):
    return json.loads((d / name).read_text())


def pct(x):
    return f"{x:+.1f} %".replace("-", "−")


def ratio(case, key="gpu_ms", stat="median"):
    return case["gated"][key][stat] / case["default"][key][stat]


def table_i(real, forced):
    fk = {c["k"]: c for c in forced["cases"]}
    print("| k (with people / of 6) | default mean | SD | gated mean | SD | gain (means) "
          "| gated / default (medians) | same, forced | paper GTX 1070 | paper Xavier |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for c in real["cases"]:
        k, d, g = c["k"], c["default"]["gpu_ms"], c["gated"]["gpu_ms"]
        gain = 100 * (g["mean"] / d["mean"] - 1)
        print(f"| {k} | {d['mean']:.1f} | {d['sd']:.1f} | {g['mean']:.1f} | {g['sd']:.1f} "
              f"| {pct(gain)} | {ratio(c):.3f} | {ratio(fk[k]):.3f} | {PAPER_GTX[k]} % "
              f"| {PAPER_XAVIER[k]} % |")


def stages(real):
    names = {"gpu.preprocess": "GPU preprocess (resize + normalise)",
             "gpu.backbone": "GPU backbone", "gpu.gate": "GPU gate",
             "gpu.extras+heads": "GPU extras + heads",
             "host.prepare": "host: upload + gather (prepare)",
             "host.decide": "host: gate decision after readback",
             "host.decode_nms": "host: decode + NMS"}
    fmt = lambda v: "–" if v is None or v == 0 else (f"{v:.3f}" if v < 0.1 else f"{v:.1f}")
    print("| stage | default | gated k = 0 | gated k = 6 | achieved GFLOP/s |")
    print("|---|---|---|---|---|")
    for key, label in names.items():
        s = real["stages"][key]
        gf = "–" if s["gflops"] is None else f"{s['gflops']:.1f}"
        print(f"| {label} | {fmt(s['default_ms'])} | {fmt(s['gated_k0_ms'])} "
              f"| {fmt(s['gated_k6_ms'])} | {gf} |")


def per_kernel(d, peak):
    rows, total = kernel_rows(d)
    print(f"Sum of the launches: {total} ms.\n")
    print("| kernel | launches | ms | share | GFLOP/s | % of the FMA probe |")
    print("|---|---|---|---|---|---|")
    for name, n, ms, share, gf in sorted(rows, key=lambda r: -float(r[2])):
        # Launches without MACs (preprocess, pools, dense layers) have no GFLOP/s.
        gf, of_peak = (gf, f"{100 * float(gf) / peak:.0f} %") if float(gf) > 0 else ("–", "–")
        note = f" ({KERNEL_NOTES[name]})" if name in KERNEL_NOTES else ""
        print(f"| `{name}`{note} | {n} | {ms} | {share} % | {gf} | {of_peak} |")


def steal(d):
    """Steal share of CPU time between the two `cpu` lines of proc_stat.txt."""
    path = d / "proc_stat.txt"
    lines = [l.split()[1:] for l in path.read_text().splitlines() if l.startswith("cpu ")] \
        if path.exists() else []
    if len(lines) < 2:
        return
    delta = [int(b) - int(a) for a, b in zip(lines[0], lines[-1])]
    print(f"Steal: {100 * delta[7] / sum(delta):.2f} % of CPU time during the run")


def kernel_rows(d):
    """(kernel, launches, ms, share %, GFLOP/s) rows of the per-kernel summary in table.md."""
    # The real-frame table.md ends with the per-kernel summary of `bench --per-op`.
    text = (d / "table.md").read_text()
    rows = re.findall(r"^\| (\S+) \| (\d+) \| ([\d.]+) \| (\d+) % \| ([\d.]+) \|$", text, re.M)
    return rows, re.search(r"sum ([\d.]+) ms", text).group(1)


def headline(d, real, forced, ort):
    peak = real["fma_peak_gflops"]
    share = lambda g: f"{g:.1f} GFLOP/s = {100 * g / peak:.1f} %"
    pw = [float(r[4]) for r in kernel_rows(d)[0] if r[0] == "pointwise_sg"]
    rk = {c["k"]: c for c in real["cases"]}
    fk = {c["k"]: c for c in forced["cases"]}
    ok = {c["k"]: c for c in ort["cases"]}
    vs_ort = [fk[k]["default"]["gpu_ms"]["mean"] / ok[k]["default"]["wall_ms"]["mean"] for k in fk]
    print("| figure | this run | goal |")
    print("|---|---|---|")
    print(f"| FMA probe | {peak:.1f} GFLOP/s | – |")
    for label, r in (("real frames", real), ("forced", forced)):
        print(f"| whole default network, {label}: k = 6 case / all default batches "
              f"| {share(r['whole_network_gflops'])} / "
              f"{share(r['whole_network_gflops_all_cases'])} | ≥ 50 % |")
    if pw:
        print(f"| 1×1 launches (`pointwise_sg`), per-launch medians | {share(pw[0])} | ≥ 60 % |")
    for k, goal in ((0, "≤ 0.80"), (6, "≤ 1.01")):
        print(f"| gated / default at k = {k}, medians, real frames | {ratio(rk[k]):.3f} "
              f"(forced {ratio(fk[k]):.3f}) | {goal} |")
    print(f"| ours / ONNX Runtime, forced default path, per case (means) "
          f"| {min(vs_ort):.1f}–{max(vs_ort):.1f}× | ≤ 5× |")


def bounds(real):
    macs = real["macs_per_frame"]
    bound0 = (macs["backbone"] + macs["gate"]) / (macs["backbone"] + macs["extras+heads"])
    bound6 = (macs["backbone"] + macs["gate"] + macs["extras+heads"]) / (
        macs["backbone"] + macs["extras+heads"])
    print(f"MAC bound of gated / default: {bound0:.3f} at k = 0, {bound6:.3f} at k = 6")
    s = real["stages"]
    pre, bb = s["gpu.preprocess"]["default_ms"], s["gpu.backbone"]["default_ms"]
    eh, gate = s["gpu.extras+heads"]["default_ms"], s["gpu.gate"]["gated_k0_ms"]
    print(f"Stage-time bound at k = 0: {(bb + gate + pre) / (bb + eh + pre):.3f}")
    gpu_driven = [c["gated_gpu_driven"]["wall_ms"]["median"] / c["gated"]["wall_ms"]["median"]
                  for c in real["cases"] if "gated_gpu_driven" in c]
    if gpu_driven:
        print(f"GPU-driven / host-readback gate, wall medians: "
              f"{min(gpu_driven):.2f}–{max(gpu_driven):.2f} over k = 0..6")


def f16_table(forced, f16):
    fk = {c["k"]: c for c in forced["cases"]}
    print("| k | f32 default | f16 default | f16 / f32 | f32 gated / default | f16 gated / default |")
    print("|---|---|---|---|---|---|")
    for c in f16["cases"]:
        a, k = fk[c["k"]], c["k"]
        d32, d16 = a["default"]["gpu_ms"]["median"], c["default"]["gpu_ms"]["median"]
        print(f"| {k} | {d32:.1f} | {d16:.1f} | {d16 / d32:.3f} | {ratio(a):.3f} "
              f"| {ratio(c):.3f} |")


def ort_table(forced, ort):
    ok = {c["k"]: c for c in ort["cases"]}
    print("| k | ours default | ORT default | ours / ORT | ours gated | ORT gated | ours / ORT |")
    print("|---|---|---|---|---|---|---|")
    for c in forced["cases"]:
        o = ok[c["k"]]
        od, og = c["default"]["gpu_ms"]["mean"], c["gated"]["gpu_ms"]["mean"]
        rd, rg = o["default"]["wall_ms"]["mean"], o["gated"]["wall_ms"]["mean"]
        print(f"| {c['k']} | {od:.1f} | {rd:.1f} | {od / rd:.2f}× | {og:.1f} | {rg:.1f} "
              f"| {og / rg:.2f}× |")
    all_ms = ort["default_batch6_all_cases_ms"]["median"]
    print(f"\nORT default SSD on six frames, median of all batches: {all_ms:.1f} ms "
          f"({ort['runtime']}, {ort['threads']} threads, {ort['machine']})")


def main():
    d = Path(sys.argv[1] if len(sys.argv) > 1 else "out/bench")
    real, forced = load(d, "bench.json"), load(d, "bench_forced.json")
    f16, ort = load(d, "bench_forced_f16.json"), load(d, "onnx_anchor.json")
    print(f"Adapter: {real['adapter']}; {real['runs']} batches per case")
    steal(d)
    print()
    for title, show in (("Headline", lambda: headline(d, real, forced, ort)),
                        ("Bounds and options", lambda: bounds(real)),
                        ("Table I (GPU time, ms per batch of six)", lambda: table_i(real, forced)),
                        ("Per stage (real frames, medians, ms)", lambda: stages(real)),
                        ("Per kernel", lambda: per_kernel(d, real["fma_peak_gflops"])),
                        ("f16 storage (forced, GPU medians, ms)", lambda: f16_table(forced, f16)),
                        ("Against ONNX Runtime (forced, means, ms)", lambda: ort_table(forced, ort))):
        print(f"## {title}\n")
        show()
        print()


if __name__ == "__main__":
    main()
