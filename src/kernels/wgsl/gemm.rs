//! Pieces shared by the register-blocked GEMM kernels (1x1, dense, the projection of the fused
//! depthwise + projection): the FMA rows of a k step, the subgroup weight and bias broadcasts,
//! and the rows of a lane.

use super::text::{guard_c, wrap, XYZW};
use super::{MAX_CN, MAX_RM, ROW_GROUP};

/// The subgroup GEMM kernels' switch for groups of rows that span frame slots (`sg_row_space`).
pub(super) const FLAT_DECL: &str =
    "override FLAT: bool = false;  // groups of rows may span frame slots (not with HAS_SCALE)\n";

/// acc_r_c += a.x*b0_c + a.y*b1_c + a.z*b2_c + a.w*b3_c for each column c.
pub(super) fn fma_block(a: &str, acc: &str) -> Vec<String> {
    let mut out = Vec::new();
    for c in 0..MAX_CN as usize {
        let lines = XYZW
            .iter()
            .enumerate()
            .map(|(j, comp)| format!("{acc}_{c} = fma(vec4<f32>({a}.{comp}), b{j}_{c}, {acc}_{c});"))
            .collect();
        out.extend(wrap(guard_c(c), lines, 0));
    }
    out
}

/// The k step of a register-blocked GEMM, rows in groups of ROW_GROUP: `load(r)` is row r's
/// `let a{r} = ...;` line (None: the a{r} are there already); acc{r}_c += a{r}.x*b0_c + ... +
/// a{r}.w*b3_c, the rows of a group taking each weight vector in turn. `row_guard(r0)` is a
/// group's condition (`guard_r`: rows past 2 behind `RM > r`; or none).
pub(super) fn fma_rows(
    load: Option<&dyn Fn(usize) -> String>,
    acc: &str,
    mc: usize,
    nrows: usize,
    row_guard: &dyn Fn(usize) -> Option<String>,
) -> Vec<String> {
    let mut out = Vec::new();
    for r0 in (0..nrows).step_by(ROW_GROUP) {
        let rows = r0..(r0 + ROW_GROUP).min(nrows);
        let mut body: Vec<String> = load.map(|f| rows.clone().map(f).collect()).unwrap_or_default();
        for c in 0..mc {
            let mut lines = Vec::new();
            for (j, comp) in XYZW.iter().enumerate() {
                for r in rows.clone() {
                    lines.push(format!("{acc}{r}_{c} = fma(vec4<f32>(a{r}.{comp}), b{j}_{c}, {acc}{r}_{c});"));
                }
            }
            body.extend(wrap(guard_c(c), lines, 0));
        }
        out.extend(wrap(row_guard(r0), body, 0));
    }
    out
}

/// Which weight vectors this lane loads for the subgroup: the 4 x CN block of a k step is
/// 4*CN vec4s, so with 8 lanes each loads ceil(CN/2) of them (one when CN <= 2).
pub(super) fn sg_lane_setup(n4: &str, indent: usize, max_cn: usize) -> Vec<String> {
    let pad = " ".repeat(indent);
    let mut out = vec![
        format!("{pad}// Lane l loads B values (j, c) = (l % 4, 2q + l / 4), q < ceil(CN / 2), of the 4 x CN"),
        format!("{pad}// block; every lane gets all of them by broadcast (registers) instead of 4*CN loads of"),
        format!("{pad}// its own."),
        format!("{pad}let bj = lane % 4u;"),
    ];
    for q in 0..max_cn / 2 {
        out.push(format!("{pad}let bc{q} = min(n0 + {}u + lane / 4u, {n4} - 1u);", 2 * q));
    }
    out
}

/// The broadcasts of one k step from weight array `w`; loads and broadcasts past CN fold away
/// (the driver removes the unused values at pipeline creation).
pub(super) fn sg_weights(w: &str, n4: &str, indent: usize, max_cn: usize) -> Vec<String> {
    let pad = " ".repeat(indent);
    let mut out = vec![format!("{pad}let mine0 = {w}[wr + bj * {n4} + bc0];")];
    for q in 1..max_cn / 2 {
        out.push(format!("{pad}var mine{q} = mine0;"));
        let load = vec![format!("mine{q} = {w}[wr + bj * {n4} + bc{q}];")];
        out.extend(wrap(Some(format!("CN > {}u", 2 * q)), load, indent));
    }
    for j in 0..4 {
        for c in 0..max_cn {
            out.push(format!("{pad}let b{j}_{c} = subgroupBroadcast(mine{}, {}u);", c / 2, (c % 2) * 4 + j));
        }
    }
    out
}

/// The CN bias vectors bb{c} of the thread's column block, loaded once before the stores (not
/// once per stored value: on lavapipe every load is a loop over the lanes, and the compiler
/// cannot reuse a load across the stores in between). Subgroup kernels share one column block
/// per subgroup, so each lane loads one bias vec4 in 8 and the others arrive by broadcast.
/// `first` is the block's first vec4 column (subgroup); the plain kernels load `nc{c}`, the
/// clamped column index.
pub(super) fn bias_block(n4: &str, max_cn: usize, subgroup: bool, indent: usize, first: &str) -> Vec<String> {
    let pad = " ".repeat(indent);
    let mut out = Vec::new();
    if subgroup {
        out.push(format!("{pad}let bm0 = bias[min({first} + lane, {n4} - 1u)];"));
        for q in 1..max_cn.div_ceil(8) {
            out.push(format!("{pad}var bm{q} = bm0;"));
            let load = vec![format!("bm{q} = bias[min({first} + {}u + lane, {n4} - 1u)];", 8 * q)];
            out.extend(wrap(Some(format!("CN > {}u", 8 * q)), load, indent));
        }
        for c in 0..max_cn {
            out.push(format!("{pad}let bb{c} = subgroupBroadcast(bm{}, {}u);", c / 8, c % 8));
        }
    } else {
        for c in 0..max_cn {
            out.push(format!("{pad}var bb{c} = vec4<f32>(0.0);"));
            out.extend(wrap(guard_c(c), vec![format!("bb{c} = bias[nc{c}];")], indent));
        }
    }
    out
}

/// The subgroup GEMM kernels' rows: a lane's RM rows (pixels) in the row space of all nwg.z
/// frame slots. `rows` is the rows per slot; `flat` the override that lets a group span slots
/// (None: always). Defines q0 (the lane's first row in the row space), nq and mp.
pub(super) fn sg_row_space(rows: &str, flat: Option<&str>) -> String {
    let mp = match flat {
        None => format!("    let mp = {rows};\n"),
        Some(flat) => format!(
            "    // Without {flat} (the SE scale is per slot, loaded once per k step) each slot's rows
    // are padded to whole groups, so that a lane's rows stay in one slot.
    var mp = rg * 8u * RM;
    if ({flat}) {{
        mp = {rows};
    }}
"
        ),
    };
    format!(
        "    // The rows of all nwg.z frame slots form one row space, cut into groups of 8 * RM rows
    // (a subgroup's). A group may span slots (several, on maps under 8 * RM pixels), so only
    // the last group of the space is partly past its end instead of the last of every slot:
    // on lavapipe the rows past the end cost their loads and FMAs like real ones. The groups
    // are spread evenly over the grid's rg places per slot plane, because lavapipe gives each
    // of its threads one contiguous share of a launch's workgroups, and groups packed at the
    // front would leave the last threads idle. Group g sits at place floor(g * ns / ng)
    // = g + floor(g * e / ng), with e = ns - ng empty places (fewer than nwg.z); a place finds
    // its group by the inverse. Written with e, the products stay below nwg.z^2 * rg, where
    // g * ns would overflow u32 on large batches.
    let rg = ({rows} + 8u * RM - 1u) / (8u * RM);
{mp}    let nq = nwg.z * mp;
    let ns = nwg.z * rg;
    let ng = (nq + 8u * RM - 1u) / (8u * RM);
    let gs = gid.z * rg + mg;
    let e = ns - ng;
    let g = gs - (gs * e) / ns;
    // Leave only when the whole subgroup has no group: the broadcasts need every lane.
    if (mg >= rg || g >= ng || g + (g * e) / ng != gs) {{
        return;
    }}
    let q0 = (g * 8u + lane) * RM;
"
    )
}

/// Per row r of a lane: its frame slot kr{r}, its row in that slot pr{r} (clamped to the last
/// one: rows past the end load in bounds) and whether it is stored, ok{r}.
pub(super) fn lane_rows(rows: &str, subgroup: bool, first: &str) -> Vec<String> {
    let mut out = Vec::new();
    for r in 0..MAX_RM {
        if subgroup {
            // sr: the row within its slot's share of the space (past `rows` only in the
            // padding of a slot without FLAT).
            out.extend([
                format!("    let qr{r} = min(q0 + {r}u, nq - 1u);"),
                format!("    let kr{r} = qr{r} / mp;"),
                format!("    let sr{r} = qr{r} - kr{r} * mp;"),
                format!("    let pr{r} = min(sr{r}, {rows} - 1u);"),
                format!("    let ok{r} = q0 + {r}u < nq && sr{r} < {rows};"),
            ]);
        } else {
            out.extend([
                format!("    let kr{r} = gid.z;"),
                format!("    let pr{r} = min({first} + {r}u, {rows} - 1u);"),
                format!("    let ok{r} = {first} + {r}u < {rows};"),
            ]);
        }
    }
    out
}

/// `var acc{r}_0 = vec4<f32>(0.0); ...` for `rows` rows of `cols` columns, one line per row.
pub(super) fn accumulators(rows: usize, cols: usize) -> Vec<String> {
    (0..rows)
        .map(|r| {
            let decls: Vec<String> = (0..cols).map(|c| format!("var acc{r}_{c} = vec4<f32>(0.0);")).collect();
            format!("    {}", decls.join(" "))
        })
        .collect()
}
