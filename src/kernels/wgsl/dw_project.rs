//! The fused MBConv depthwise + projection 1x1 kernel, unrolled for one kernel size and stride.

use super::depthwise::dw_shape;
use super::gemm::{fma_rows, sg_lane_setup, sg_weights};
use super::text::{act, indent, HEADER};
use super::DWP_MAX_CN;

/// Output pixels along x and output rows of each lane's block.
const RX: u32 = 8;
const RY: u32 = 4;

fn head(ks: u32, st: u32) -> String {
    format!(
        "// Fused MBConv depthwise {ks}x{ks} (stride {st}) + projection 1x1 for blocks without squeeze-excitation,
// for adapters whose subgroups are exactly 8 consecutive invocations (lavapipe on AVX2). The 8
// lanes of a subgroup take 8 blocks of 4 x 8 output pixels and one block of CN output vec4s;
// the loop runs over the depthwise channel vec4s (the projection's k steps): per step the lanes
// share that vec4's taps and its projection weights by subgroupBroadcast, compute the
// depthwise values of their 32 pixels in registers (act applied) and feed them to the GEMM.
// The depthwise map is never stored. Output: the projection (no activation), + residual.
//   d[p][c] = act(b[c] + sum_{{ky,kx}} x[f][oy*S-PT+ky][ox*S-PL+kx][c] * w[ky][kx][c])
//   y[k][p][n] = bp[n] + sum_c d[p][c] * wp[c][n] (+ res[f][p][n]),  f = frames[k]
{}override N4: u32;
override HAS_RES: bool = false;
override CN: u32 = 4u;

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> wp: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> bp: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> res: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> frames: array<u32>;
@group(0) @binding(7) var<storage, read_write> y: array<vec4<f32>>;

{}
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {{
    let xb = (WO + {RX}u - 1u) / {RX}u;
    let nq = ((HO + {RY}u - 1u) / {RY}u) * xb;
    let ncb = (N4 + CN - 1u) / CN;
    let sg = gid.x / 8u;
    let nb = sg % ncb;
    let qg = sg / ncb;
    if (qg * 8u >= nq) {{
        return;
    }}
    let live = qg * 8u + lane < nq;
    let q = min(qg * 8u + lane, nq - 1u);
    let ox0 = (q % xb) * {RX}u;
    let oy0 = (q / xb) * {RY}u;
    let n0 = nb * CN;
    let k = gid.z;
    let f = frames[k];
    let xbase = f * H * W * C4;
    let ix0 = i32(ox0 * STRIDE) - i32(PAD_L);
",
        dw_shape(Some((ks, st))),
        act(false)
    )
}

/// One step of the channel loop: the taps of channel vec4 c4 by broadcast, the depthwise
/// values of the lane's RY x RX pixels in registers (d{j}_{p}), act applied (a{row}).
fn depthwise_step(ks: u32, st: u32) -> Vec<String> {
    let seg = (RX - 1) * st + ks;
    let mut l = Vec::new();
    for qq in 0..(ks * ks).div_ceil(8) {
        l.push(format!("        let wl{qq} = w[min({}u + lane, KS * KS - 1u) * C4 + c4];", 8 * qq));
    }
    l.extend((0..ks * ks).map(|t| format!("        let t{t} = subgroupBroadcast(wl{}, {}u);", t / 8, t % 8)));
    l.push("        let db = bias[c4];".into());
    for j in 0..RY {
        let decls: Vec<String> = (0..RX).map(|p| format!("var d{j}_{p} = db;")).collect();
        l.push(format!("        {}", decls.join(" ")));
    }
    for r in 0..(RY - 1) * st + ks {
        l.push("        {".into());
        l.push(format!("            let iy = i32(oy0 * STRIDE + {r}u) - i32(PAD_T);"));
        l.push("            if (iy >= 0 && iy < i32(H)) {".into());
        l.push("                let row = xbase + u32(iy) * W * C4 + c4;".into());
        l.push(format!("                var v: array<vec4<f32>, {seg}>;"));
        for sx in 0..seg {
            l.push(format!(
                "                {{ let ix = ix0 + {sx}; if (ix >= 0 && ix < i32(W)) {{ v[{sx}] = x[row + u32(ix) * C4]; }} }}"
            ));
        }
        for j in 0..RY {
            let Some(ky) = r.checked_sub(j * st).filter(|&ky| ky < ks) else { continue };
            for kx in 0..ks {
                for p in 0..RX {
                    let (v, t) = (p * st + kx, ky * ks + kx);
                    l.push(format!("                d{j}_{p} = fma(v[{v}], t{t}, d{j}_{p});"));
                }
            }
        }
        l.push("            }".into());
        l.push("        }".into());
    }
    for j in 0..RY {
        let acts: Vec<String> = (0..RX).map(|p| format!("let a{} = act(d{j}_{p});", j * RX + p)).collect();
        l.push(format!("        {}", acts.join(" ")));
    }
    l
}

/// dw_project for `ks` x `ks` at stride `st`: the depthwise conv of an MBConv block without
/// squeeze-excitation and its projection 1x1 conv in one launch, so that the depthwise map is
/// never stored and read back. The 8 lanes of a subgroup take 8 blocks of RY x RX output pixels
/// (as in depthwise_sg) and one column block of the projection; the k loop of the projection
/// GEMM runs over the depthwise channel vec4s: per step the lanes share that vec4's taps and
/// the projection weights by subgroupBroadcast, compute the depthwise values of their 32 pixels
/// in registers and feed them to the GEMM (32 rows x CN columns per lane, FMAs in row pairs).
/// f32 text before `typed_storage`.
pub(super) fn dw_project(ks: u32, st: u32) -> String {
    let max_cn = DWP_MAX_CN as usize;
    let rows: Vec<(u32, u32)> = (0..RY).flat_map(|j| (0..RX).map(move |p| (j, p))).collect();
    let mut l = vec![HEADER.to_string(), head(ks, st)];
    l.extend(super::gemm::accumulators(rows.len(), max_cn));
    l.extend(sg_lane_setup("N4", 4, max_cn));
    l.push("    for (var c4 = 0u; c4 < C4; c4++) {".into());
    l.extend(depthwise_step(ks, st));
    l.push("        let wr = c4 * 4u * N4;".into());
    l.extend(sg_weights("wp", "N4", 8, max_cn));
    l.extend(indent(fma_rows(None, "acc", max_cn, rows.len(), &|_| None), 8));
    l.push("    }".into());
    l.extend((0..max_cn).map(|c| format!("    let bb{c} = bp[min(n0 + {c}u, N4 - 1u)];")));
    for (r, (j, p)) in rows.iter().enumerate() {
        l.push(format!("    if (live && oy0 + {j}u < HO && ox0 + {p}u < WO) {{"));
        l.push(format!("        let m = (oy0 + {j}u) * WO + ox0 + {p}u;"));
        for c in 0..max_cn {
            l.push(format!("        if (CN > {c}u && n0 + {c}u < N4) {{"));
            l.push(format!("            var o = acc{r}_{c} + bb{c};"));
            l.push(format!("            if (HAS_RES) {{ o = o + res[(f * HO * WO + m) * N4 + n0 + {c}u]; }}"));
            l.push(format!("            y[(k * HO * WO + m) * N4 + n0 + {c}u] = o;"));
            l.push("        }".into());
        }
        l.push("    }".into());
    }
    l.push("}".into());
    l.join("\n") + "\n"
}
