//! The register-blocked depthwise KSxKS kernels: depthwise_rb (any kernel size up to 5, stride
//! up to 2) and depthwise_sg / depthwise_sgh (unrolled for one kernel size and stride, taps
//! shared across a subgroup of 8; sgh over packed f16 words).

use super::text::{act, indent, replace_word, wrap, HEADER, PACK_FNS, UNUSED_ALIASES};
use super::{MAX_KS, MAX_RX, MAX_RY, MAX_SEG};

/// The depthwise conv's shape overrides (maps, padding, activation), shared by the depthwise
/// kernels and the fused depthwise + projection; KS and STRIDE are constants where the kernel
/// is unrolled for one pair.
pub(super) fn dw_shape(fixed: Option<(u32, u32)>) -> String {
    let ks_stride = match fixed {
        Some((ks, st)) => format!("const KS: u32 = {ks}u;\nconst STRIDE: u32 = {st}u;\n"),
        None => "override KS: u32;\noverride STRIDE: u32;\n".to_string(),
    };
    format!(
        "override H: u32;
override W: u32;
override C4: u32;
override HO: u32;
override WO: u32;
{ks_stride}override PAD_T: u32;
override PAD_L: u32;
override ACT: u32 = 0u;
"
    )
}

/// Overrides, bindings and activation of both depthwise kernels (the block sizes differ).
fn dw_decls(block_overrides: &str, fixed: Option<(u32, u32)>) -> String {
    format!(
        "{}{block_overrides}

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> frames: array<u32>;
@group(0) @binding(4) var<storage, read_write> y: array<vec4<f32>>;

{}",
        dw_shape(fixed),
        act(false)
    )
}

/// One input row of the plain kernel: load its segment, then each of the KS taps (behind
/// override guards, weights loaded per tap from row offset `wr`) into every pixel.
fn dw_row() -> Vec<String> {
    let mut l = vec![format!("var v: array<vec4<f32>, {MAX_SEG}>;")];
    for s in 0..MAX_SEG {
        let body = vec![
            format!("let ix = ix0 + {s};"),
            "if (ix >= 0 && ix < i32(W)) {".into(),
            format!("    v[{s}] = x[row + u32(ix) * C4];"),
            "}".into(),
        ];
        // Segments of at least 4 pixels (RX 4 at stride 1, KS 1) are always loaded.
        let cond = (s >= 4).then(|| format!("(RX - 1u) * STRIDE + KS > {s}u"));
        l.extend(wrap(cond, body, 0));
    }
    l.push("let wr = ky * KS * C4 + c;".into());
    for kx in 0..MAX_KS {
        let mut body = vec![format!("let wk = w[wr + {kx}u * C4];")];
        for p in 0..MAX_RX {
            let fma = format!("acc{p} = fma(v[{p}u * STRIDE + {kx}u], wk, acc{p});");
            if p < 4 {
                body.push(fma);
            } else {
                body.extend([format!("if (RX > {p}u) {{"), format!("    {fma}"), "}".into()]);
            }
        }
        l.extend(wrap((kx >= 3).then(|| format!("KS > {kx}u")), body, 0));
    }
    l
}

/// depthwise_rb, f32 text before `typed_storage`.
pub(super) fn depthwise() -> String {
    let head = "// Depthwise KSxKS convolution for CPU adapters: each thread computes RX consecutive output
// pixels along x for one vec4 of channels, loading each input row segment once into
// registers and reusing it for every tap and pixel (RX pixels x KS taps per row from
// (RX-1)*STRIDE + KS loads instead of RX*KS). Same contract and bindings as depthwise.wgsl.
//   y[k][oy][ox][c] = act(b[c] + sum_{ky,kx} x[f][oy*S-PT+ky][ox*S-PL+kx][c] * w[ky][kx][c])

"
    .to_string()
        + &dw_decls("override RX: u32 = 4u;      // output pixels per thread: 4 or 8", None)
        + "
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let xb = (WO + RX - 1u) / RX;
    let i = gid.x;
    if (i >= HO * xb * C4) {
        return;
    }
    let c = i % C4;
    let q = i / C4;
    let ox0 = (q % xb) * RX;
    let oy = q / xb;
    let k = gid.z;
    let xbase = frames[k] * H * W * C4;
    let ix0 = i32(ox0 * STRIDE) - i32(PAD_L);
    let b = bias[c];
";
    let mut l = vec![HEADER.to_string(), head];
    l.extend((0..MAX_RX).map(|p| format!("    var acc{p} = b;")));
    l.extend(
        [
            "    for (var ky = 0u; ky < KS; ky++) {",
            "        let iy = i32(oy * STRIDE + ky) - i32(PAD_T);",
            "        if (iy < 0 || iy >= i32(H)) {",
            "            continue;",
            "        }",
            "        let row = xbase + u32(iy) * W * C4 + c;",
        ]
        .map(String::from),
    );
    l.extend(indent(dw_row(), 8));
    l.push("    }".into());
    l.push("    let ybase = (k * HO + oy) * WO;".into());
    for p in 0..MAX_RX {
        l.push(format!("    if (RX > {p}u && ox0 + {p}u < WO) {{"));
        l.push(format!("        y[(ybase + ox0 + {p}u) * C4 + c] = act(acc{p});"));
        l.push("    }".into());
    }
    l.push("}".into());
    l.join("\n") + "\n"
}

const PACKED_DW_NOTE: &str =
    "// Packed f16 (depthwise_sgh_*): x and y are words of 8 f16 channels (byte for byte the layout
// of vec4<f16> arrays), so \"one vec4 of channels\" above is one word of 8 here: a thread computes
// two channel vec4s (lo, hi) from each loaded word and every access moves 8 channels; weights
// and bias stay f32 vec4 arrays as in depthwise.wgsl, x and y are vec4<u32> words. The storage
// aliases below are unused by the bindings; f16 storage rewrites them in every activation kernel.
";

/// The declarations of depthwise_sg (`packed`: x and y as words of 8 f16 channels).
fn sg_decls(ks: u32, st: u32, packed: bool) -> String {
    let decls = dw_decls(
        "override RX: u32 = 8u;      // output pixels along x per thread: 4 to 8
override RY: u32 = 4u;      // output rows per thread: 1, 2 or 4",
        Some((ks, st)),
    );
    if !packed {
        return decls;
    }
    let decls = decls.replace("override C4: u32;", "override C8: u32;          // channels / 8");
    let decls = replace_word(&decls, "x: array<vec4<f32>>", "x: array<vec4<u32>>");
    let decls = replace_word(&decls, "y: array<vec4<f32>>", "y: array<vec4<u32>>");
    format!("{UNUSED_ALIASES}\n{decls}\n{PACK_FNS}")
}

fn sg_head(ks: u32, st: u32, packed: bool, cu: &str) -> String {
    format!(
        "// Subgroup depthwise {ks}x{ks} convolution, stride {st}, for adapters whose subgroups are exactly
// 8 consecutive invocations (lavapipe on AVX2): each thread computes RY output rows x RX output
// pixels along x for one vec4 of channels. The 8 lanes of a subgroup share the channel vec4 and
// take 8 consecutive pixel blocks (row-major over the output), so each lane loads at most 4 of
// the KS*KS tap weights and gets the rest by subgroupBroadcast; each input row segment is loaded
// once into registers and feeds every tap, pixel and output row that uses it. Same contract and
// bindings as depthwise.wgsl (KS and STRIDE are constants here).
//   y[k][oy][ox][c] = act(b[c] + sum_{{ky,kx}} x[f][oy*S-PT+ky][ox*S-PL+kx][c] * w[ky][kx][c])
{}
{}
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {{
    let xb = (WO + RX - 1u) / RX;
    let nq = ((HO + RY - 1u) / RY) * xb;
    let sg = gid.x / 8u;
    let c = sg % {cu};
    let qg = sg / {cu};
    // Leave only when the whole subgroup is past the end: the broadcasts need every lane.
    if (qg * 8u >= nq) {{
        return;
    }}
    // Lanes past the last pixel block compute the last one again and do not store it.
    let live = qg * 8u + lane < nq;
    let q = min(qg * 8u + lane, nq - 1u);
    let ox0 = (q % xb) * RX;
    let oy0 = (q / xb) * RY;
    let k = gid.z;
    let xbase = frames[k] * H * W * {cu};
    let ix0 = i32(ox0 * STRIDE) - i32(PAD_L);
",
        if packed { PACKED_DW_NOTE } else { "" },
        sg_decls(ks, st, packed)
    )
}

/// The halves of a thread's channels: one vec4 (""), or the lo and hi vec4s of a packed word.
fn halves(packed: bool) -> &'static [&'static str] {
    if packed {
        &["L", "H"]
    } else {
        &[""]
    }
}

/// A half's channel vec4 in the f32 weight and bias arrays.
fn weight_col(h: &str) -> &'static str {
    match h {
        "L" => "2u * c",
        "H" => "2u * c + 1u",
        _ => "c",
    }
}

/// Accumulators (bias) and the tap weights, tap t from lane t % 8 of load t / 8.
fn sg_setup(ks: u32, packed: bool) -> Vec<String> {
    let mut l = Vec::new();
    for h in halves(packed) {
        for j in 0..MAX_RY {
            let decls: Vec<String> = (0..MAX_RX).map(|p| format!("var acc{h}{j}_{p} = b{h};")).collect();
            l.push(format!("    {}", decls.join(" ")));
        }
    }
    l.push(format!("    // Lane l loads taps l, l + 8, ... (the {} taps of the kernel).", ks * ks));
    let c4 = if packed { "2u * C8" } else { "C4" };
    for h in halves(packed) {
        let wc = weight_col(h);
        l.push(format!("    let wl{h}0 = w[min(lane, KS * KS - 1u) * {c4} + {wc}];"));
        for q in 1..(ks * ks).div_ceil(8) {
            l.push(format!("    let wl{h}{q} = w[min({}u + lane, KS * KS - 1u) * {c4} + {wc}];", 8 * q));
        }
        l.extend((0..ks * ks).map(|t| format!("    let t{h}{t} = subgroupBroadcast(wl{h}{}, {}u);", t / 8, t % 8)));
    }
    l
}

/// Input row `r` of the RY output rows: load its segment once, then feed every output row it
/// belongs to.
fn sg_row(ks: u32, st: u32, packed: bool, r: u32) -> Vec<String> {
    let cu = if packed { "C8" } else { "C4" };
    let seg = (MAX_RX - 1) * st + ks;
    let mut row = vec![
        format!("let iy = i32(oy0 * STRIDE + {r}u) - i32(PAD_T);"),
        "if (iy >= 0 && iy < i32(H)) {".into(),
        format!("    let row = xbase + u32(iy) * W * {cu} + c;"),
    ];
    row.extend(halves(packed).iter().map(|h| format!("    var v{h}: array<vec4<f32>, {seg}>;")));
    for sx in 0..seg {
        let mut load = vec![format!("let ix = ix0 + {sx};"), "if (ix >= 0 && ix < i32(W)) {".into()];
        if packed {
            load.extend([
                "    let u = x[row + u32(ix) * C8];".to_string(),
                format!("    vL[{sx}] = lo(u);"),
                format!("    vH[{sx}] = hi(u);"),
            ]);
        } else {
            load.push(format!("    v[{sx}] = x[row + u32(ix) * C4];"));
        }
        load.push("}".into());
        // The pixels of the smallest block (RX 4) are always loaded.
        let cond = (sx >= st * 3 + ks).then(|| format!("(RX - 1u) * {st}u + {ks}u > {sx}u"));
        row.extend(indent(wrap(cond, load, 0), 4));
    }
    for j in 0..MAX_RY {
        let Some(ky) = r.checked_sub(j * st).filter(|&ky| ky < ks) else { continue };
        let mut taps = Vec::new();
        for h in halves(packed) {
            for kx in 0..ks {
                for p in 0..MAX_RX {
                    let (v, t) = (p * st + kx, ky * ks + kx);
                    let fma = format!("acc{h}{j}_{p} = fma(v{h}[{v}], t{h}{t}, acc{h}{j}_{p});");
                    if p < 4 {
                        taps.push(fma);
                    } else {
                        taps.extend([format!("if (RX > {p}u) {{"), format!("    {fma}"), "}".into()]);
                    }
                }
            }
        }
        row.extend(indent(wrap((j > 0).then(|| format!("RY > {j}u")), taps, 0), 4));
    }
    row.push("}".into());
    row
}

/// depthwise_sg for `ks` x `ks` at stride `st`: RY rows x RX pixels per thread, taps shared by
/// subgroup broadcast. The input rows of the RY output rows overlap (KS - STRIDE rows in
/// common), so each input row segment is loaded once and feeds every output row it belongs to.
/// Kernel size and stride are fixed per kernel (broadcast lanes and register indices must be
/// constants; one kernel per pair keeps each pipeline's shader small, which is most of its
/// compile time). `packed`: depthwise_sgh, the same over words of 8 f16 channels. The f32
/// kernel's text is before `typed_storage`.
pub(super) fn depthwise_sg(ks: u32, st: u32, packed: bool) -> String {
    let cu = if packed { "C8" } else { "C4" }; // channel units per pixel: words or vec4s
    let mut head = sg_head(ks, st, packed, cu);
    for h in halves(packed) {
        head += &format!("    let b{h} = bias[{}];\n", weight_col(h));
    }
    let mut l = vec![HEADER.to_string(), head];
    l.extend(sg_setup(ks, packed));
    for r in 0..(MAX_RY - 1) * st + ks {
        // Input row r is needed by the RY output rows when r < (RY - 1) * STRIDE + KS.
        let cond = (r >= ks).then(|| format!("RY > {}u", (r - ks) / st + 1));
        l.extend(indent(wrap(cond, sg_row(ks, st, packed, r), 0), 4));
    }
    for j in 0..MAX_RY {
        for p in 0..MAX_RX {
            l.push(format!("    if (RY > {j}u && oy0 + {j}u < HO && RX > {p}u && ox0 + {p}u < WO && live) {{"));
            let at = format!("((k * HO + oy0 + {j}u) * WO + ox0 + {p}u) * {cu} + c");
            if packed {
                l.push(format!("        y[{at}] = pack8(act(accL{j}_{p}), act(accH{j}_{p}));"));
            } else {
                l.push(format!("        y[{at}] = act(acc{j}_{p});"));
            }
            l.push("    }".into());
        }
    }
    l.push("}".into());
    l.join("\n") + "\n"
}
