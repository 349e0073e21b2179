//! The register-blocked 1x1 convolution kernels: pointwise_rb (plain), pointwise_sg (weights
//! shared across a subgroup of 8 by broadcast) and pointwise_sgh (packed f16 words).

use super::gemm::{accumulators, bias_block, fma_block, fma_rows, lane_rows, sg_lane_setup, sg_weights, FLAT_DECL};
use super::text::{act, guard_c, guard_r, indent, wrap, HEADER, PACK_FNS, UNUSED_ALIASES};
use super::{MAX_CN, MAX_CN_SG, MAX_RM};

const SG_INTRO: &str = "// Subgroup variant (pointwise_sg), for adapters whose subgroups are exactly 8
// consecutive invocations (lavapipe on AVX2): the 8 lanes of a subgroup share one column block
// and take 8 consecutive row blocks; of the 4 x CN weight vectors of a k step each lane loads
// ceil(CN/2) and the others arrive by subgroupBroadcast, so weights cost an eighth of the
// loads.
";

const PLAIN_MAIN: &str = "@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let ncb = (N4 + CN - 1u) / CN;
    let nb = gid.x % ncb;
    let m0 = (gid.x / ncb) * RM;
    if (m0 >= M) {
        return;
    }
";

/// The subgroup kernel's entry and grid (`n4`: its vec4 output columns).
fn sg_main(n4: &str) -> String {
    format!(
        "@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32,
        @builtin(num_workgroups) nwg: vec3<u32>) {{
    let ncb = ({n4} + CN - 1u) / CN;
    let sg = gid.x / 8u;
    let nb = sg % ncb;
    let mg = sg / ncb;
"
    ) + &super::gemm::sg_row_space("M", Some("FLAT"))
}

fn decls(subgroup: bool) -> String {
    let cn = if subgroup { format!("1 to {MAX_CN_SG}") } else { "1, 2, 4 or 8".to_string() };
    format!(
        "// 1x1 convolution as a register-blocked GEMM for CPU adapters: each thread computes RM rows
// (pixels) x CN vec4 columns (output channels), reading A = x (vec4 over input channels) and
// B = w straight from storage, every value reused from registers RM or 4*CN times. Same
// contract, bindings and fusions (SE scale on the input, bias, activation, residual) as
// pointwise.wgsl, which stays the kernel for GPUs.
//   y[k][m][n] = act(sum_c (x[f][m][c] * s[k][c]) * w[c][n] + b[n]) (+ r[f][m][n]),  f = frames[k]

override M: u32;
override K4: u32;
override N4: u32;
override ACT: u32 = 0u;
override HAS_SCALE: bool = false;
override HAS_RES: bool = false;
{}override RM: u32 = 8u;      // rows per thread: 2, 4 or 8
override CN: u32 = 2u;      // vec4 columns per thread: {cn}

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> scale: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> res: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> frames: array<u32>;
@group(0) @binding(6) var<storage, read_write> y: array<vec4<f32>>;

{}
",
        if subgroup { FLAT_DECL } else { "" },
        act(true)
    )
}

/// pointwise_rb (plain) or pointwise_sg (`subgroup`), f32 text before `typed_storage`.
pub(super) fn pointwise(subgroup: bool) -> String {
    let mc = if subgroup { MAX_CN_SG } else { MAX_CN } as usize;
    let head = format!(
        "{}{}{}    let n0 = nb * CN;
    // Rows and columns past the edge read the last valid one (in bounds) and are not stored.
",
        if subgroup { SG_INTRO } else { "" },
        decls(subgroup),
        if subgroup { sg_main("N4") } else { PLAIN_MAIN.to_string() }
    );
    let mut l = vec![HEADER.to_string(), head];
    l.extend(lane_rows("M", subgroup, "m0"));
    for r in 0..MAX_RM {
        l.push(format!("    let xr{r} = (frames[kr{r}] * M + pr{r}) * K4;"));
    }
    if !subgroup {
        // The subgroup kernel indexes its weights through sg_lane_setup's bc{q}.
        l.extend((0..mc).map(|c| format!("    let nc{c} = min(n0 + {c}u, N4 - 1u);")));
    }
    l.extend(accumulators(MAX_RM as usize, mc));
    if subgroup {
        l.extend(sg_lane_setup("N4", 4, mc));
    }
    l.push("    for (var k4 = 0u; k4 < K4; k4++) {".into());
    l.push("        let wr = k4 * 4u * N4;".into());
    if subgroup {
        l.extend(sg_weights("w", "N4", 8, mc));
    } else {
        for j in 0..4 {
            l.extend((0..mc).map(|c| format!("        let b{j}_{c} = w[wr + {j}u * N4 + nc{c}];")));
        }
    }
    l.push("        var s = vec4<f32>(1.0);".into());
    l.push("        if (HAS_SCALE) {".into());
    l.push("            // All rows of a lane are in slot kr0 (the plain grid has one slot per plane; the".into());
    l.push("            // subgroup kernel runs with FLAT off where there is a scale).".into());
    l.push("            s = scale[kr0 * K4 + k4];".into());
    l.push("        }".into());
    let load = |r: usize| format!("let a{r} = x[xr{r} + k4] * s;");
    l.extend(indent(fma_rows(Some(&load), "acc", mc, MAX_RM as usize, &guard_r), 8));
    l.push("    }".into());
    l.extend(bias_block("N4", mc, subgroup, 4, "n0"));
    for r in 0..MAX_RM as usize {
        let mut body = vec![format!("if (ok{r}) {{")];
        for c in 0..mc {
            let inner = vec![
                format!("let n = n0 + {c}u;"),
                "if (n < N4) {".into(),
                format!("    var v = act(acc{r}_{c} + bb{c});"),
                "    if (HAS_RES) {".into(),
                format!("        v = v + res[(frames[kr{r}] * M + pr{r}) * N4 + n];"),
                "    }".into(),
                format!("    y[(kr{r} * M + pr{r}) * N4 + n] = v;"),
                "}".into(),
            ];
            body.extend(indent(wrap(guard_c(c), inner, 0), 4));
        }
        body.push("}".into());
        l.extend(wrap(guard_r(r), body, 4));
    }
    l.push("}".into());
    l.join("\n") + "\n"
}

fn sgh_intro() -> String {
    format!(
        "{HEADER}
// Packed-f16 subgroup variant of pointwise_sg (f16 storage, channels a multiple of 8).
// Feature maps and weights are read and written as vec4<u32> words holding 8 f16 values
// (pack2x16float pairs: byte for byte the layout of vec4<f16> arrays, so the other kernels
// read and write the same tensors as vec4<f16>). On lavapipe every divergent access is a loop
// over the lanes that costs about the same whatever its width, so 8 channels per access halve
// the accesses per FMA against vec4 loads (docs/PERFORMANCE.md, examples/load_probe.rs).
// Arithmetic is f32. The storage aliases below are not used by the bindings (they are u32
// words); they are there because f16 storage rewrites them in every activation kernel.
//   y[k][m][n] = act(sum_c (x[f][m][c] * s[k][c]) * w[c][n] + b[n]) (+ r[f][m][n]),  f = frames[k]

{UNUSED_ALIASES}
override M: u32;
override K8: u32;           // input channels / 8
override N8: u32;           // output channels / 8
override ACT: u32 = 0u;
override HAS_SCALE: bool = false;
override HAS_RES: bool = false;
{FLAT_DECL}override RM: u32 = 8u;      // rows per thread: 2, 4 or 8
override CN: u32 = 8u;      // vec4 columns per thread: 2, 4 or 8 (pairs of them per word)

@group(0) @binding(0) var<storage, read> x: array<vec4<u32>>;
@group(0) @binding(1) var<storage, read> w: array<vec4<u32>>;      // [K][N8]
@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> scale: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> res: array<vec4<u32>>;
@group(0) @binding(5) var<storage, read> frames: array<u32>;
@group(0) @binding(6) var<storage, read_write> y: array<vec4<u32>>;

{}
{PACK_FNS}
",
        act(true)
    )
}

/// pointwise_sgh: per k step 8 input channels; lane l loads the weight words of input channel l
/// (CN/2 of them) and every lane gets all 8 channels' words by broadcast.
pub(super) fn pointwise_sg_packed() -> String {
    let words = MAX_CN as usize / 2;
    // The subgroup kernel's grid, with N4 = 2 * N8 vec4 columns.
    let head = sgh_intro()
        + &sg_main("2u * N8")
        + "    let p0 = nb * CN / 2u;      // first word column
    // Rows and columns past the edge read the last valid one (in bounds) and are not stored.
";
    let mut l = vec![head];
    l.extend(lane_rows("M", true, "m0"));
    for r in 0..MAX_RM {
        l.push(format!("    let xr{r} = (frames[kr{r}] * M + pr{r}) * K8;"));
    }
    l.extend((0..words).map(|q| format!("    let wc{q} = min(p0 + {q}u, N8 - 1u);")));
    l.extend(accumulators(MAX_RM as usize, MAX_CN as usize));
    l.push("    for (var k8 = 0u; k8 < K8; k8++) {".into());
    l.push("        let wr = (k8 * 8u + lane) * N8;".into());
    l.push("        let mine0 = w[wr + wc0];".into());
    for q in 1..words {
        l.push(format!("        var mine{q} = mine0;"));
        l.extend(wrap(Some(format!("CN > {}u", 2 * q)), vec![format!("mine{q} = w[wr + wc{q}];")], 8));
    }
    // Unpack before the broadcasts: each lane converts only its own words (CN/2 of them), not
    // all 8 lanes' words.
    for q in 0..words {
        l.push(format!("        let wl{q} = lo(mine{q});"));
        l.push(format!("        let wh{q} = hi(mine{q});"));
    }
    l.extend(packed_scale());
    for r in 0..MAX_RM as usize {
        match guard_r(r) {
            None => l.push(format!("        let xa{r} = x[xr{r} + k8];")),
            Some(g) => {
                l.push(format!("        var xa{r} = vec4<u32>(0u);"));
                l.extend(wrap(Some(g), vec![format!("xa{r} = x[xr{r} + k8];")], 8));
            }
        }
    }
    // Two halves of the k step (input channels 0..3, 4..7), each its own scope so that only
    // 4 x CN weight vectors are live at a time, as in pointwise_sg.
    for (half, (unpack, s)) in [("lo", "s_lo"), ("hi", "s_hi")].into_iter().enumerate() {
        let mut body = Vec::new();
        for j in 0..4 {
            for q in 0..words {
                body.push(format!("let b{j}_{} = subgroupBroadcast(wl{q}, {}u);", 2 * q, 4 * half + j));
                body.push(format!("let b{j}_{} = subgroupBroadcast(wh{q}, {}u);", 2 * q + 1, 4 * half + j));
            }
        }
        for r in 0..MAX_RM as usize {
            let mut inner = vec![format!("let a{r} = {unpack}(xa{r}) * {s};")];
            inner.extend(fma_block(&format!("a{r}"), &format!("acc{r}")));
            body.extend(wrap(guard_r(r), inner, 0));
        }
        l.extend(wrap(None, body, 8));
    }
    l.push("    }".into());
    // The block's CN bias vec4s (columns 2 * p0 ..), one load per lane, shared by broadcast.
    l.extend(bias_block("2u * N8", MAX_CN as usize, true, 4, "2u * p0"));
    l.extend(packed_stores(words));
    l.push("}".into());
    l.join("\n") + "\n"
}

/// The SE scale of the packed k step's 8 input channels.
fn packed_scale() -> Vec<String> {
    [
        "        var s_lo = vec4<f32>(1.0);",
        "        var s_hi = vec4<f32>(1.0);",
        "        if (HAS_SCALE) {",
        "            // All rows of a lane are in slot kr0 (FLAT is off where there is a scale).",
        "            s_lo = scale[kr0 * 2u * K8 + 2u * k8];",
        "            s_hi = scale[kr0 * 2u * K8 + 2u * k8 + 1u];",
        "        }",
    ]
    .map(String::from)
    .to_vec()
}

/// Each row's words: two columns' vec4s per word, + residual, packed.
fn packed_stores(words: usize) -> Vec<String> {
    let mut l = Vec::new();
    for r in 0..MAX_RM as usize {
        let mut body = vec![format!("if (ok{r}) {{")];
        for q in 0..words {
            let inner = vec![
                format!("let p = p0 + {q}u;"),
                "if (p < N8) {".into(),
                format!("    var v0 = act(acc{r}_{} + bb{});", 2 * q, 2 * q),
                format!("    var v1 = act(acc{r}_{} + bb{});", 2 * q + 1, 2 * q + 1),
                "    if (HAS_RES) {".into(),
                format!("        let rv = res[(frames[kr{r}] * M + pr{r}) * N8 + p];"),
                "        v0 = v0 + lo(rv);".into(),
                "        v1 = v1 + hi(rv);".into(),
                "    }".into(),
                format!("    y[(kr{r} * M + pr{r}) * N8 + p] = pack8(v0, v1);"),
                "}".into(),
            ];
            let cond = (q > 0).then(|| format!("CN > {}u", 2 * q));
            body.extend(indent(wrap(cond, inner, 0), 4));
        }
        body.push("}".into());
        l.extend(wrap(guard_r(r), body, 4));
    }
    l
}
