//! The register-blocked dense KHxKW convolution kernels: conv2d_rb (plain), conv2d_sg (weights
//! shared across a subgroup of 8) and conv2d_sg_v4 (conv2d_sg storing whole vec4s).

use super::gemm::{accumulators, bias_block, fma_rows, lane_rows, sg_lane_setup, sg_row_space, sg_weights};
use super::text::{act, guard_c, guard_r, indent, wrap, HEADER};
use super::{MAX_CN, MAX_CN_SG, MAX_RM};

const PLAIN_CONV_MAIN: &str = "@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let co4n = (CO + 3u) / 4u;
    let ncb = (co4n + CN - 1u) / CN;
    let nb = gid.x % ncb;
    let p0 = (gid.x / ncb) * RM;
    let npix = HO * WO;
    if (p0 >= npix) {
        return;
    }
";

const SG_CONV_INTRO: &str = "// Subgroup variant (conv2d_sg), for adapters whose subgroups are exactly 8 consecutive
// invocations: the 8 lanes share one output-channel block and take 8 consecutive pixel
// blocks; of the 4 x CN weight vectors of a (tap, input vec4) step each lane loads ceil(CN/2)
// and gets the others by subgroupBroadcast.
";

const SG_CONV_MAIN: &str = "@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32,
        @builtin(num_workgroups) nwg: vec3<u32>) {
    let co4n = (CO + 3u) / 4u;
    let ncb = (co4n + CN - 1u) / CN;
    let sg = gid.x / 8u;
    let nb = sg % ncb;
    let mg = sg / ncb;
    let npix = HO * WO;
";

const VEC4_STORE_INTRO: &str =
    "// Vec4-store variant (conv2d_sg_v4): the same kernel, for outputs whose layout is whole
// vec4s (CO, OUT_FRAME, OUT_OFFSET, OUT_PIX and, where SPLIT < CO, SPLIT, OUT2_OFFSET and
// OUT2_PIX multiples of 4: every dense layer of the two-class models; `Conv2d::vec4_store`).
// Each result is one vec4 store instead of four scalar ones: on lavapipe each store is a loop
// over the lanes, and the stem (32 outputs for 27 MACs each) spent a large part of its time
// storing.
";

// Float offset `at` of channel `c` of output pixel `p` in frame slot `k` (channels from SPLIT
// on in the second region), for both store functions below.
const OUT_AT: [&str; 4] = [
    "var at = k * OUT_FRAME + OUT_OFFSET + p * OUT_PIX + c;",
    "if (c >= SPLIT) {",
    "    at = k * OUT_FRAME + OUT2_OFFSET + p * OUT2_PIX + (c - SPLIT);",
    "}",
];

fn out_at(pad: usize) -> String {
    OUT_AT.iter().map(|l| format!("{}{l}\n", " ".repeat(pad))).collect()
}

fn store_scalar() -> String {
    format!(
        "// The output is scalar (the heads write into concatenated maps at free offsets). The trip
// count is left to run time on purpose: unrolled, the 4 guarded stores of each of the RM x CN
// results made this kernel the slowest to compile by far, for no faster run.
fn store(k: u32, p: u32, co4: u32, v: vec4<f32>) {{
    let n = min(4u, CO - min(co4 * 4u, CO));
    for (var j = 0u; j < n; j++) {{
        let c = co4 * 4u + j;
{}        y[at] = v[j];
    }}
}}
",
        out_at(8)
    )
}

fn store_vec4() -> String {
    format!(
        "// The output is whole vec4s (see above): `at` is a multiple of 4.
fn store(k: u32, p: u32, co4: u32, v: vec4<f32>) {{
    let c = co4 * 4u;
{}    y[at / 4u] = v;
}}
",
        out_at(4)
    )
}

fn decls(subgroup: bool, vec4_store: bool) -> String {
    let cn = if subgroup { format!("1 to {MAX_CN_SG}") } else { "1, 2, 4 or 8".to_string() };
    format!(
        "{}{}// Dense KHxKW convolution for CPU adapters, register-blocked like pointwise_rb: each
// thread computes RM output pixels x CN vec4 output channels, looping over taps and input
// channels; per tap the pixels' input offsets and validity (zero padding) are computed once.
// Same contract and bindings as conv2d.wgsl (scalar output with free strides for the heads,
// channels from SPLIT on in a second region: both heads of a level in one launch):
//   y[k * OUT_FRAME + OUT_OFFSET + p * OUT_PIX + co] = act(b[co] + sum x[f][iy][ix][ci] * w[ky][kx][ci][co])
//   (co >= SPLIT: y[k * OUT_FRAME + OUT2_OFFSET + p * OUT2_PIX + co - SPLIT] instead)

override H: u32;
override W: u32;
override C4: u32;
override HO: u32;
override WO: u32;
override KH: u32;
override KW: u32;
override STRIDE: u32;
override PAD_T: u32;
override PAD_L: u32;
override CO: u32;
override ACT: u32 = 0u;
override OUT_FRAME: u32;
override OUT_OFFSET: u32 = 0u;
override OUT_PIX: u32;
override SPLIT: u32 = 4294967295u;  // co >= SPLIT: y[k * OUT_FRAME + OUT2_OFFSET + p * OUT2_PIX + co - SPLIT]
override OUT2_OFFSET: u32 = 0u;
override OUT2_PIX: u32 = 0u;
override RM: u32 = 8u;      // output pixels per thread: 2, 4 or 8
override CN: u32 = 2u;      // vec4 output channels per thread: {cn}

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> frames: array<u32>;
@group(0) @binding(4) var<storage, read_write> y: array<{}>;

{}
{}
",
        if subgroup { SG_CONV_INTRO } else { "" },
        if vec4_store { VEC4_STORE_INTRO } else { "" },
        if vec4_store { "vec4<f32>" } else { "f32" },
        act(true),
        if vec4_store { store_vec4() } else { store_scalar() },
    )
}

/// Per tap: each row's input offset and zero-padding factor.
fn tap_rows() -> Vec<String> {
    let mut l = Vec::new();
    for r in 0..MAX_RM as usize {
        l.push(format!("        var xr{r} = 0u;"));
        l.push(format!("        var z{r} = 0.0;"));
        let body = vec![
            format!("let iy = oy{r} + ky;"),
            format!("let ix = ox{r} + kx;"),
            "let ok = iy >= 0 && iy < i32(H) && ix >= 0 && ix < i32(W);".into(),
            format!("xr{r} = select(0u, (fb{r} + u32(iy) * W + u32(ix)) * C4, ok);"),
            format!("z{r} = select(0.0, 1.0, ok);"),
        ];
        l.extend(wrap(guard_r(r), body, 8));
    }
    l
}

/// conv2d_rb (plain), conv2d_sg (`subgroup`) or conv2d_sg_v4 (`subgroup`, `vec4_store`), f32
/// text before `typed_storage`.
pub(super) fn conv2d(subgroup: bool, vec4_store: bool) -> String {
    let mc = if subgroup { MAX_CN_SG } else { MAX_CN } as usize;
    let main = if subgroup { SG_CONV_MAIN.to_string() + &sg_row_space("npix", None) } else { PLAIN_CONV_MAIN.into() };
    let mut l = vec![HEADER.to_string(), decls(subgroup, vec4_store) + &main + "    let n0 = nb * CN;\n"];
    l.extend(lane_rows("npix", subgroup, "p0"));
    for r in 0..MAX_RM {
        l.push(format!("    let fb{r} = frames[kr{r}] * H * W;"));
        l.push(format!("    let oy{r} = i32((pr{r} / WO) * STRIDE) - i32(PAD_T);"));
        l.push(format!("    let ox{r} = i32((pr{r} % WO) * STRIDE) - i32(PAD_L);"));
    }
    if !subgroup {
        l.extend((0..MAX_CN).map(|c| format!("    let nc{c} = min(n0 + {c}u, co4n - 1u);")));
    }
    l.extend(accumulators(MAX_RM as usize, mc));
    l.push("    for (var t = 0u; t < KH * KW; t++) {".into());
    l.push("        let ky = i32(t / KW);".into());
    l.push("        let kx = i32(t % KW);".into());
    l.extend(tap_rows());
    if subgroup {
        l.extend(sg_lane_setup("co4n", 8, mc));
    }
    l.push("        let wt = t * C4 * 4u;".into());
    l.push("        for (var ci = 0u; ci < C4; ci++) {".into());
    l.push("            let wr = (wt + ci * 4u) * co4n;".into());
    if subgroup {
        l.extend(sg_weights("w", "co4n", 12, mc));
    } else {
        for j in 0..4 {
            l.extend((0..MAX_CN).map(|c| format!("            let b{j}_{c} = w[wr + {j}u * co4n + nc{c}];")));
        }
    }
    let load = |r: usize| format!("let a{r} = x[xr{r} + ci] * z{r};");
    l.extend(indent(fma_rows(Some(&load), "acc", mc, MAX_RM as usize, &guard_r), 12));
    l.push("        }".into());
    l.push("    }".into());
    l.extend(bias_block("co4n", mc, subgroup, 4, "n0"));
    for r in 0..MAX_RM as usize {
        let mut body = vec![format!("if (ok{r}) {{")];
        for c in 0..mc {
            let inner = vec![
                format!("if (n0 + {c}u < co4n) {{"),
                format!("    store(kr{r}, pr{r}, n0 + {c}u, act(acc{r}_{c} + bb{c}));"),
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
