#!/usr/bin/env python3
"""ONNX Runtime (CPU) anchor for `gated-ssd bench`: the paper's Table I with the same model in ORT.

    python3 tools/bench/onnx_anchor.py [--weights FILE] [--runs 50] [--warmup 2] [--cases 0,1,..,6]
                                       [--threads T] [--json OUT] [--onnx-dir DIR] [--compare BENCH.json]

1. Exports the model of WEIGHTS (a `state_dict()` of tools/gated_ssd/model.py in safetensors;
   default weights/person.safetensors) to ONNX, float32, fixed 300x300, dynamic batch, as three
   graphs, and checks each against PyTorch (max|ort - torch| / max|torch| per output, <= 1e-4):
     backbone_gate.onnx  input [N,3,300,300] (normalised) -> tap0, tap1, tap2, gate_logits [N,2]
     heads.onnx          tap0 [K,40,38,38], tap1 [K,112,19,19], tap2 [K,1280,10,10]
                         -> bbox_regression [K,8732,4], cls_logits [K,8732,C]   (extras + heads)
     full.onnx           input -> bbox_regression, cls_logits                   (default SSD)
2. Times them with CPUExecutionProvider on the paper's protocol: for each case k, RUNS batches of
   six frames (after WARMUP untimed ones), default and gated interleaved batch by batch like the
   Rust bench:
     default: full.onnx on the 6 frames
     gated:   backbone_gate.onnx on the 6 frames; the host gathers the k positive frames' taps
              (numpy fancy indexing); heads.onnx on those k frames if k > 0.
   The gate's decision is FORCED (frames 0..k-1 are the positives); inputs are random but fixed
   pixels, normalised beforehand (a CNN's time does not depend on content). Timed:
   network only (the inference calls and the gather) - no preprocessing, decode or NMS - to
   match the engine's GPU-time column.
3. Prints a markdown table in the paper's layout and writes --json OUT in the Rust bench's key
   layout (cases[].default / cases[].gated with wall_ms {mean,min,max,sd,median}).
   --compare BENCH.json (the Rust bench's --json) also prints ours / ONNX Runtime per case.
"""
import argparse
import json
import os
import platform
import statistics
import sys
import time
import warnings

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, os.path.join(ROOT, "tools"))
sys.path.insert(0, os.path.join(ROOT, "tools", "fixtures"))
from gated_ssd.model import IMAGE_MEAN, IMAGE_STD  # noqa: E402
from torch_reference import load_weights, model_from_state_dict  # noqa: E402

BATCH = 6
SIZE = 300
TOL = 1e-4
TAP_NAMES = ["tap0", "tap1", "tap2"]
HEAD_NAMES = ["bbox_regression", "cls_logits"]


# ---------------------------------------------------------------------------------------------
# the three graphs
# ---------------------------------------------------------------------------------------------
class BackboneGate(torch.nn.Module):
    def __init__(self, m):
        super().__init__()
        self.backbone, self.gate = m.backbone, m.gate

    def forward(self, x):
        t0, t1, t2 = self.backbone.taps(x)
        return t0, t1, t2, self.gate(t2)


class Heads(torch.nn.Module):  # extras + SSD heads on the taps of the dispatched frames
    def __init__(self, m):
        super().__init__()
        self.backbone, self.head = m.backbone, m.head

    def forward(self, t0, t1, t2):
        h = self.head(self.backbone.extras([t0, t1, t2]))
        return h["bbox_regression"], h["cls_logits"]


class Full(torch.nn.Module):  # default SSD: no gate
    def __init__(self, m):
        super().__init__()
        self.backbone, self.head = m.backbone, m.head

    def forward(self, x):
        h = self.head(self.backbone.extras(self.backbone.taps(x)))
        return h["bbox_regression"], h["cls_logits"]


def export(module, args, path, input_names, output_names, batch_dim, exporter, opset):
    """Export with a dynamic batch axis; returns (exporter used, opset of the file)."""
    if exporter == "auto":
        try:
            import onnxscript  # noqa: F401
            exporter = "dynamo"
        except ImportError:
            exporter = "legacy"
    if exporter == "dynamo":
        batch = torch.export.Dim(batch_dim, min=1, max=64)
        shapes = tuple({0: batch} for _ in input_names)  # positional, one per input
        prog = torch.onnx.export(module, args, None, input_names=input_names, output_names=output_names,
                                 dynamic_shapes=shapes, opset_version=max(opset, 18), dynamo=True,
                                 external_data=False)
        prog.save(path, external_data=False)
    else:
        axes = {n: {0: batch_dim} for n in input_names + output_names}
        with warnings.catch_warnings():  # "legacy TorchScript-based ONNX export" deprecation
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(module, args, path, input_names=input_names, output_names=output_names,
                              dynamic_axes=axes, opset_version=opset, dynamo=False, do_constant_folding=True)
    import onnx
    proto = onnx.load(path)
    onnx.checker.check_model(proto)
    opset = max(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx"))
    return exporter, opset


def rel_diff(ort_out, ref):
    ref = ref.detach().double().numpy()
    scale = max(float(np.abs(ref).max()), 1e-30)
    return float(np.abs(ort_out.astype(np.float64) - ref).max()) / scale, scale


def verify(name, sess, feeds, refs, out_names, problems):
    outs = sess.run(out_names, feeds)
    for n, o, r in zip(out_names, outs, refs):
        if tuple(o.shape) != tuple(r.shape):
            problems.append(f"{name}:{n} shape {o.shape} != torch {tuple(r.shape)}")
            print(f"  {name:18s} {n:16s} SHAPE MISMATCH {o.shape} vs {tuple(r.shape)}")
            continue
        d, scale = rel_diff(o, r)
        ok = d <= TOL
        print(f"  {name:18s} {n:16s} {str(list(o.shape)):22s} max|diff|/max|ref| {d:.2e} "
              f"(max|ref| {scale:.3g}) {'ok' if ok else 'FAIL'}")
        if not ok:
            problems.append(f"{name}:{n} relative diff {d:.3e} > {TOL}")
    return outs


def verification_frames(model, gen):
    """Six image-like frames through the model's own transform (normalisation, resize to 300x300).

    Not white noise: on noise, synthetic (untrained) weights blow activations up (max|tap2| ~1e4
    vs ~10 on images) and float32 itself loses ~1e-2 relative (torch f32 vs f64) by tap2, so any
    two correct float32 implementations disagree beyond the tolerance. On image-like inputs
    torch f32 vs f64 is ~1e-5, and that is what the graphs are checked on."""
    from torch_reference import load_image
    d = os.path.join(ROOT, "tests", "fixtures", "images")
    files = sorted(os.path.join(d, f) for f in os.listdir(d) if f.endswith(".png"))[:BATCH] if os.path.isdir(d) else []
    imgs = [load_image(f) for f in files]
    while len(imgs) < BATCH:  # smooth random images (bilinear upsampling of 6x6 random pixels)
        lo = torch.rand(1, 3, 6, 6, generator=gen)
        imgs.append(torch.nn.functional.interpolate(lo, size=(SIZE, SIZE), mode="bilinear",
                                                    align_corners=False)[0])
    with torch.no_grad():
        x = model.transform(imgs)[0].tensors.contiguous()
    src = (f"{len(files)} fixture images + {BATCH - len(files)} smooth random images" if files
           else f"{BATCH} smooth random images")
    return x, src


# ---------------------------------------------------------------------------------------------
# timing
# ---------------------------------------------------------------------------------------------
def stats(v):
    """mean / min / max / sample SD / median (the Rust bench's Stats::of); None if empty."""
    if not v:
        return None
    return {"mean": statistics.fmean(v), "min": min(v), "max": max(v),
            "sd": statistics.stdev(v) if len(v) > 1 else 0.0, "median": statistics.median(v)}


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def available_cores():
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--weights", help="weights (default weights/person.safetensors)")
    ap.add_argument("--runs", type=int, default=50, help="timed batches of six per case (default 50)")
    ap.add_argument("--warmup", type=int, default=2, help="untimed batches before each case (default 2)")
    ap.add_argument("--cases", default="0,1,2,3,4,5,6", help="values of k (default 0..6)")
    ap.add_argument("--threads", type=int, default=0,
                    help="ORT intra-op threads (default 0 = all cores available to this process)")
    ap.add_argument("--json", metavar="OUT", help="write machine-readable results")
    ap.add_argument("--onnx-dir", default=os.path.join("out", "bench", "onnx"),
                    help="where the three .onnx files go (default out/bench/onnx)")
    ap.add_argument("--exporter", choices=["auto", "legacy", "dynamo"], default="auto",
                    help="torch.onnx exporter (auto: dynamo if onnxscript is installed, else legacy)")
    ap.add_argument("--opset", type=int, default=17, help="ONNX opset (the dynamo exporter needs >= 18)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the fixed random input batch")
    ap.add_argument("--compare", metavar="BENCH_JSON",
                    help="the Rust bench's --json: also print ours / ONNX Runtime per case")
    a = ap.parse_args()

    import onnxruntime as ort

    cases = [int(s) for s in a.cases.split(",") if s.strip()]
    if a.runs < 1 or any(k < 0 or k > BATCH for k in cases):
        sys.exit("--runs must be at least 1 and every k in 0..6")
    weights = a.weights or os.path.join("weights", "person.safetensors")
    if not os.path.exists(weights):
        alt = os.path.join(ROOT, "weights", "person.safetensors")
        if a.weights is None and os.path.exists(alt):
            weights = alt
        else:
            sys.exit(f"weights {weights!r} not found (give --weights FILE; for a synthetic one: "
                     f"python3 tools/fixtures/make_goldens.py --check --write-weights /tmp/synth.safetensors)")

    # ---- model and export -----------------------------------------------------------------
    torch.set_num_threads(available_cores())
    sd, meta = load_weights(weights)
    model, arch, classes = model_from_state_dict(sd, meta)
    model = model.float().eval()
    bg, hd, full = BackboneGate(model).eval(), Heads(model).eval(), Full(model).eval()
    os.makedirs(a.onnx_dir, exist_ok=True)
    paths = {n: os.path.join(a.onnx_dir, n + ".onnx") for n in ("backbone_gate", "heads", "full")}
    print(f"weights: {weights} (arch {arch}, {len(classes)} classes)")
    gen = torch.Generator().manual_seed(a.seed)
    ex2 = torch.randn(2, 3, SIZE, SIZE, generator=gen)  # export example: batch 2, checked at other sizes
    with torch.no_grad():
        taps2 = [t.contiguous() for t in bg(ex2)[:3]]
        t_exp = time.perf_counter()
        used, opset = export(bg, (ex2,), paths["backbone_gate"], ["input"], TAP_NAMES + ["gate_logits"], "N",
                      a.exporter, a.opset)
        export(hd, tuple(taps2), paths["heads"], TAP_NAMES, HEAD_NAMES, "K", used, a.opset)
        export(full, (ex2,), paths["full"], ["input"], HEAD_NAMES, "N", used, a.opset)
    print(f"exported to {a.onnx_dir}/ with torch {torch.__version__} ({used} exporter, opset {opset}) "
          f"in {time.perf_counter() - t_exp:.1f} s")

    # ---- sessions -------------------------------------------------------------------------
    cores = available_cores()
    threads = a.threads or cores
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    prov = ["CPUExecutionProvider"]
    s_bg = ort.InferenceSession(paths["backbone_gate"], so, providers=prov)
    s_hd = ort.InferenceSession(paths["heads"], so, providers=prov)
    s_full = ort.InferenceSession(paths["full"], so, providers=prov)
    thread_setting = (f"intra_op_num_threads={threads}" + (" (all cores)" if threads == cores else "")
                      + ", inter_op_num_threads=1, ORT_SEQUENTIAL, ORT_ENABLE_ALL")

    # ---- verification against PyTorch (at batch sizes other than the export's) -------------
    x6, src = verification_frames(model, gen)
    print(f"verification vs PyTorch float32 on {src} (tolerance {TOL:g} of each output's max|ref|):")
    problems = []
    with torch.no_grad():
        ref_bg = bg(x6)
        ref_full = full(x6)
        sel = [0, 2, 5]
        ref_hd = hd(*[t[sel].contiguous() for t in ref_bg[:3]])
    x6n = x6.numpy()
    o_bg = verify("backbone_gate[6]", s_bg, {"input": x6n}, ref_bg, TAP_NAMES + ["gate_logits"], problems)
    verify("heads[3]", s_hd, {n: t[sel].contiguous().numpy() for n, t in zip(TAP_NAMES, ref_bg[:3])},
           ref_hd, HEAD_NAMES, problems)
    o_full = verify("full[6]", s_full, {"input": x6n}, ref_full, HEAD_NAMES, problems)
    # the gated flow end to end, all in ORT: heads(gather(backbone_gate)) == full on those frames
    o_chain = s_hd.run(HEAD_NAMES, {n: o_bg[i][sel] for i, n in enumerate(TAP_NAMES)})
    for n, o, f in zip(HEAD_NAMES, o_chain, o_full):
        d, _ = rel_diff(o, torch.from_numpy(f[sel]))
        print(f"  {'gated vs full':18s} {n:16s} frames {sel}: max|diff|/max|ref| {d:.2e} "
              f"{'ok' if d <= TOL else 'FAIL'}")
        if d > TOL:
            problems.append(f"gated chain vs full:{n} relative diff {d:.3e} > {TOL}")
    if problems:
        print("VERIFICATION FAILED:\n  " + "\n  ".join(problems))
        sys.exit(1)
    del model, bg, hd, full, ref_bg, ref_full, ref_hd, sd

    # ---- timing -----------------------------------------------------------------------------
    # random pixels in [0, 1), normalised like the model's transform: fixed, prepared beforehand
    rng = np.random.default_rng(a.seed)
    mean = np.array(IMAGE_MEAN, np.float32)[:, None, None]
    std = np.array(IMAGE_STD, np.float32)[:, None, None]
    x = np.ascontiguousarray((rng.random((BATCH, 3, SIZE, SIZE), dtype=np.float32) - mean) / std)
    if not all(np.isfinite(o).all() for o in s_full.run(HEAD_NAMES, {"input": x})):
        sys.exit("the timing input gives non-finite outputs")
    feed = {"input": x}
    clk = time.perf_counter

    def run_default():
        t0 = clk()
        s_full.run(HEAD_NAMES, feed)
        return (clk() - t0) * 1e3

    def run_gated(k):
        t0 = clk()
        taps = s_bg.run(TAP_NAMES + ["gate_logits"], feed)
        t1 = clk()
        # gate decision forced: frames 0..k-1 are the positives; gather them on the host
        idx = np.flatnonzero(np.arange(BATCH) < k)
        heads_ms = None
        if k > 0:
            sub = {n: taps[i][idx] for i, n in enumerate(TAP_NAMES)}
            t2 = clk()
            s_hd.run(HEAD_NAMES, sub)
            t3 = clk()
            heads_ms = (t3 - t2) * 1e3
        else:
            t2 = t3 = clk()
        return (t3 - t0) * 1e3, (t1 - t0) * 1e3, (t2 - t1) * 1e3, heads_ms

    # one untimed pass over every shape first (first-run allocations, kernel selection)
    run_default()
    for k in cases:
        run_gated(k)

    load_before = os.getloadavg()
    print(f"\ntiming: onnxruntime {ort.__version__} CPUExecutionProvider, {thread_setting}; "
          f"{a.runs} batches of {BATCH} per case after {a.warmup} warm-up; load average {load_before[0]:.2f}")
    results, pooled_default = [], []
    for k in cases:
        d_wall, g_wall, g_bg, g_gather, g_heads = [], [], [], [], []
        for b in range(a.warmup + a.runs):
            dw = run_default()
            gw, gb, gg, gh = run_gated(k)
            if b >= a.warmup:
                d_wall.append(dw)
                g_wall.append(gw)
                g_bg.append(gb)
                g_gather.append(gg)
                if gh is not None:
                    g_heads.append(gh)
        r = {"k": k,
             "default": {"wall_ms": stats(d_wall), "gpu_ms": None},
             "gated": {"wall_ms": stats(g_wall), "gpu_ms": None, "backbone_gate_ms": stats(g_bg),
                       "gather_ms": stats(g_gather), "heads_ms": stats(g_heads)}}
        pooled_default += d_wall
        dm, gm = r["default"]["wall_ms"]["mean"], r["gated"]["wall_ms"]["mean"]
        print(f"  k={k}: default {dm:.2f} ms, gated {gm:.2f} ms ({100 * (gm / dm - 1):+.1f} %)", flush=True)
        results.append(r)
    load_after = os.getloadavg()

    # ---- report -----------------------------------------------------------------------------
    runtime = f"onnxruntime {'.'.join(ort.__version__.split('.')[:2])} CPU"
    machine = f"{cpu_model()}, {os.cpu_count()} cores"
    equip = f"ORT {ort.__version__} CPU, {threads} thr"
    md = (f"ONNX Runtime anchor: {runtime} ({ort.__version__}, CPUExecutionProvider, {thread_setting}) on "
          f"{machine}; load average {load_before[0]:.2f} before / {load_after[0]:.2f} after.\n\n"
          f"Inputs: fixed random-pixel 6x3x300x300 tensor, normalised beforehand; FORCED gate decisions (frames 0..k-1 positive); "
          f"{a.runs} batches of six per case, {a.warmup} warm-up batches; reported clock: wall time of the "
          f"network only (inference calls + host gather; no preprocessing, decode or NMS).\n\n")
    md += ("| Case | frames with / without people | Equipment | default mean, ms | min | max | SD "
           "| gated mean, ms | min | max | SD | gain, % |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    for r in results:
        d, g = r["default"]["wall_ms"], r["gated"]["wall_ms"]
        md += (f"| {r['k'] + 1} | {r['k']} / {BATCH - r['k']} | {equip} | {d['mean']:.2f} | {d['min']:.2f} | "
               f"{d['max']:.2f} | {d['sd']:.2f} | {g['mean']:.2f} | {g['min']:.2f} | {g['max']:.2f} | "
               f"{g['sd']:.2f} | {100 * (g['mean'] / d['mean'] - 1):+.2f} |\n")
    md += "\nGated path per call, median ms per batch (heads run on the k positive frames only):\n\n"
    md += "| k | backbone+gate (6 frames) | gather | extras+heads (k frames) | gated total |\n|---|---|---|---|---|\n"
    fmt = lambda s: "-" if s is None else f"{s['median']:.2f}"  # noqa: E731
    for r in results:
        g = r["gated"]
        md += (f"| {r['k']} | {fmt(g['backbone_gate_ms'])} | {fmt(g['gather_ms'])} | {fmt(g['heads_ms'])} | "
               f"{fmt(g['wall_ms'])} |\n")
    pooled = stats(pooled_default)
    md += (f"\nDefault SSD, 6 frames (full.onnx), all {len(pooled_default)} timed batches of every case: "
           f"median {pooled['median']:.2f} ms, mean {pooled['mean']:.2f} ms, min {pooled['min']:.2f} ms per batch "
           f"({pooled['median'] / BATCH:.2f} ms per frame at the median).\n")

    if a.compare:
        md += compare_table(a.compare, results)
    print()
    print(md)

    if a.json:
        doc = {"runtime": runtime, "onnxruntime_version": ort.__version__, "provider": "CPUExecutionProvider",
               "threads": threads, "thread_setting": thread_setting, "machine": machine,
               "loadavg_before_after": [load_before[0], load_after[0]],
               "weights": os.path.abspath(weights), "arch": arch, "num_classes": len(classes),
               "exporter": f"torch {torch.__version__} {used}, opset {opset}", "forced_gate": True,
               "input": f"fixed random pixels U[0,1) [{BATCH},3,{SIZE},{SIZE}] (seed {a.seed}), normalised beforehand",
               "clock": "host wall time of the network calls (+ gather for gated); no pre/post-processing",
               "runs": a.runs, "warmup": a.warmup, "default_batch6_all_cases_ms": pooled, "cases": results}
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        with open(a.json, "w") as f:
            json.dump(doc, f, indent=2)
        print(f"wrote {a.json}", file=sys.stderr)


def compare_table(path, results):
    """ours / ONNX Runtime per case from the Rust bench's --json (GPU time if it has it, else wall)."""
    with open(path) as f:
        ours = json.load(f)
    by_k = {c["k"]: c for c in ours.get("cases", [])}
    out = (f"\nours / ONNX Runtime (ours: {path}, adapter {ours.get('adapter', '?')}; ours uses GPU time when "
           f"measured, else wall time; ORT: network wall time):\n\n"
           "| k | ours default, ms | ORT default, ms | ours / ORT | ours gated, ms | ORT gated, ms | ours / ORT |\n"
           "|---|---|---|---|---|---|---|\n")
    for r in results:
        c = by_k.get(r["k"])
        if c is None:
            continue
        cells = []
        for mode in ("default", "gated"):
            o = c[mode].get("gpu_ms") or c[mode].get("wall_ms")
            t = r[mode]["wall_ms"]["mean"]
            cells += [f"{o['mean']:.2f}", f"{t:.2f}", f"{o['mean'] / t:.2f}x"] if o else ["-", f"{t:.2f}", "-"]
        out += f"| {r['k']} | " + " | ".join(cells) + " |\n"
    return out


if __name__ == "__main__":
    main()
