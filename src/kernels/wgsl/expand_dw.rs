//! The fused MBConv expand 1x1 + depthwise kernel, unrolled for one kernel size, stride and
//! number of input channels.

use super::text::{act, indent, wrap, HEADER, XYZW};

/// Output pixels along x and output rows per thread.
const RX: u32 = 8;
const RY: u32 = 4;

fn head(ks: u32, st: u32, k4: u32) -> String {
    let seg = (RX - 1) * st + ks;
    let kin = 4 * k4;
    format!(
        "// Fused MBConv expand + depthwise {ks}x{ks} convolution, stride {st}, {kin} input channels, for
// adapters whose subgroups are exactly 8 consecutive invocations (lavapipe on AVX2). Each thread
// computes RY = {RY} output rows x RX = {RX} output pixels along x for one vec4 of the expanded
// channels; the 8 lanes of a subgroup take 8 consecutive channel vec4s of the same pixel block.
// Each input row segment ({seg} pixels x {k4} vec4s) is loaded once per subgroup, a vec4 per lane in
// turn, and shared by subgroupBroadcast; every lane expands each pixel of it for its own
// channels and feeds the depthwise taps from registers. The expanded map is never stored.
//   e[f][iy][ix][c] = act(be[c] + sum_i x[f][iy][ix][i] * we[i][c])       (zero outside the map)
//   y[k][oy][ox][c] = act(b[c] + sum_{{ky,kx}} e[f][oy*S-PT+ky][ox*S-PL+kx][c] * w[ky][kx][c])
// with f = frames[k]; x has K4 vec4s per pixel, e and y C4.

override H: u32;
override W: u32;
override C4: u32;          // expanded channels / 4
override HO: u32;
override WO: u32;
const KS: u32 = {ks}u;
const STRIDE: u32 = {st}u;
const K4: u32 = {k4}u;          // input channels / 4
const RX: u32 = {RX}u;
const RY: u32 = {RY}u;
override PAD_T: u32;
override PAD_L: u32;
override ACT: u32 = 0u;

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> we: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> be: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> frames: array<u32>;
@group(0) @binding(6) var<storage, read_write> y: array<vec4<f32>>;

{}
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {{
    let xb = (WO + RX - 1u) / RX;
    let nq = ((HO + RY - 1u) / RY) * xb;
    let cb = (C4 + 7u) / 8u;
    let sg = gid.x / 8u;
    let q = sg / cb;
    // The pixel block is the subgroup's: leave only when it is past the end (the broadcasts
    // need every lane).
    if (q >= nq) {{
        return;
    }}
    // Lanes past the last channel vec4 load and compute with the last one and do not store.
    let cl = (sg % cb) * 8u + lane;
    let live = cl < C4;
    let c = min(cl, C4 - 1u);
    let ox0 = (q % xb) * RX;
    let oy0 = (q / xb) * RY;
    let k = gid.z;
    let xbase = frames[k] * H * W * K4;
    let ix0 = i32(ox0 * STRIDE) - i32(PAD_L);
    // Row offset of the segment's first vec4 (negative where the segment starts in the padding).
    let s0 = ix0 * i32(K4) + i32(lane);
    // This lane's expand weights (GEMM row i, channel vec4 c) and depthwise taps.
",
        act(false)
    )
}

/// Input row `r`: its segment loaded a vec4 per lane, each pixel expanded from the broadcasts
/// and fed to the taps of every output row that uses it.
fn row(ks: u32, st: u32, k4: u32, r: u32) -> Vec<String> {
    let seg = (RX - 1) * st + ks;
    let nel = seg * k4;
    let mut row = vec![
        format!("let iy = i32(oy0 * STRIDE + {r}u) - i32(PAD_T);"),
        "if (iy >= 0 && iy < i32(H)) {".into(),
        "    let row = xbase + u32(iy) * W * K4;".into(),
        format!("    // The segment's {nel} vec4s, lane l holding vec4 8 * j + l in a{{j}}."),
    ];
    for j in 0..nel.div_ceil(8) {
        let mut cond = "s >= 0 && s < i32(W * K4)".to_string();
        if nel - 8 * j < 8 {
            cond += &format!(" && lane < {}u", nel - 8 * j);
        }
        row.extend([
            format!("    var a{j} = vec4<f32>(0.0);"),
            "    {".into(),
            format!("        let s = s0 + {};", 8 * j),
            format!("        if ({cond}) {{"),
            format!("            a{j} = x[row + u32(s)];"),
            "        }".into(),
            "    }".into(),
        ]);
    }
    row.push(format!("    var v: array<vec4<f32>, {seg}>;"));
    for sx in 0..seg {
        let mut body = vec!["var e = eb;".to_string()];
        for kv in 0..k4 {
            let el = sx * k4 + kv;
            body.push(format!("let a_{kv} = subgroupBroadcast(a{}, {}u);", el / 8, el % 8));
            for (comp, ch) in XYZW.iter().zip(4 * kv..4 * kv + 4) {
                body.push(format!("e = fma(vec4<f32>(a_{kv}.{comp}), e{ch}, e);"));
            }
        }
        body.extend([format!("let ix = ix0 + {sx};"), "if (ix >= 0 && ix < i32(W)) {".into()]);
        body.extend([format!("    v[{sx}] = act(e);"), "}".into()]);
        row.extend(indent(wrap(None, body, 0), 4));
    }
    for j in 0..RY {
        let Some(ky) = r.checked_sub(j * st).filter(|&ky| ky < ks) else { continue };
        for kx in 0..ks {
            for p in 0..RX {
                row.push(format!("    acc{j}_{p} = fma(v[{}], t{}, acc{j}_{p});", p * st + kx, ky * ks + kx));
            }
        }
    }
    row.push("}".into());
    row
}

/// expand_dw for `ks` x `ks` at stride `st` with `k4` input vec4s: the expand 1x1 conv of an
/// MBConv block computed where its depthwise conv reads it, so that the expanded map (6x the
/// block's input channels, the largest tensors of the network) is never stored. The 8 lanes of
/// a subgroup take 8 consecutive expanded channel vec4s of one block of RY x RX output pixels:
/// the input row segment they all need (K4 vec4s per pixel) is loaded once, each lane loading
/// one vec4 in eight, and shared by subgroupBroadcast; each lane then expands every pixel of
/// the segment for its own channels (K4 * 4 FMAs per pixel) and feeds the depthwise taps from
/// registers. Input channels, kernel size and stride are fixed per kernel (broadcast lanes and
/// register indices must be constants). f32 text before `typed_storage`.
pub(super) fn expand_dw(ks: u32, st: u32, k4: u32) -> String {
    let mut l = vec![HEADER.to_string(), head(ks, st, k4)];
    l.extend((0..4 * k4).map(|i| format!("    let e{i} = we[{i}u * C4 + c];")));
    l.push("    let eb = be[c];".into());
    l.extend((0..ks * ks).map(|t| format!("    let t{t} = w[{t}u * C4 + c];")));
    l.push("    let b = bias[c];".into());
    for j in 0..RY {
        let decls: Vec<String> = (0..RX).map(|p| format!("var acc{j}_{p} = b;")).collect();
        l.push(format!("    {}", decls.join(" ")));
    }
    for r in 0..(RY - 1) * st + ks {
        l.extend(indent(wrap(None, row(ks, st, k4, r), 0), 4));
    }
    for j in 0..RY {
        for p in 0..RX {
            l.push(format!("    if (oy0 + {j}u < HO && ox0 + {p}u < WO && live) {{"));
            l.push(format!("        y[((k * HO + oy0 + {j}u) * WO + ox0 + {p}u) * C4 + c] = act(acc{j}_{p});"));
            l.push("    }".into());
        }
    }
    l.push("}".into());
    l.join("\n") + "\n"
}
