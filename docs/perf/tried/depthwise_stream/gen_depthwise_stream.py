DW_ST = DW_SG    # (KS, STRIDE): one depthwise_st_k{KS}s{STRIDE}.wgsl each


def depthwise_stream(ks, st):
    """depthwise_st_k{ks}s{st}.wgsl: a thread owns one vec4 of channels and a strip of RX output
    pixels along x, and walks down the whole map. The last KS input row segments stay in
    registers, so each output row loads only the STRIDE new ones: an input value is loaded
    about once per strip instead of once per block of rows, and the taps are loaded once per
    thread. Unrolled by KS output rows, so that the window's slots are fixed names: input row
    r = oy * STRIDE + ky (counted from the top padding) lives in slot r % KS, which is
    (t * STRIDE + ky) % KS at step t of the unrolled group."""
    seg = (MAX_RX - 1) * st + ks           # input pixels a row segment needs at RX = 8
    min_seg = (4 - 1) * st + ks            # ... at RX = 4
    decls = dw_decls("override RX: u32 = 8u;      // output pixels along x per thread: 4 to 8", ks, st)
    L = [HEADER, f"""// Streaming depthwise {ks}x{ks} convolution, stride {st}, for CPU adapters (lavapipe): each thread
// computes a strip of RX output pixels along x, for one vec4 of channels, over every output row.
// It keeps the last {ks} input row segments in registers (a window) and loads only the {st} new
// row{"s" if st > 1 else ""} each output row needs, so each input value is loaded about once per strip, and
// its {ks * ks} tap weights once per thread. On lavapipe every storage access is a loop over the lanes
// and costs as much as ~18 FMAs (docs/PERFORMANCE.md), so fewer accesses per output is what
// makes a depthwise kernel fast there. Consecutive invocations take consecutive channel vec4s
// (coalesced); no subgroup operations. Same contract and bindings as depthwise.wgsl (KS and
// STRIDE are constants here).
//   y[k][oy][ox][c] = act(b[c] + sum_{{ky,kx}} x[f][oy*S-PT+ky][ox*S-PL+kx][c] * w[ky][kx][c])

""" + decls + """
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let xb = (WO + RX - 1u) / RX;
    let i = gid.x;
    if (i >= xb * C4) {
        return;
    }
    let c = i % C4;
    let ox0 = (i / C4) * RX;
    let k = gid.z;
    let xbase = frames[k] * H * W * C4 + c;
    let ix0 = i32(ox0 * STRIDE) - i32(PAD_L);
    let b = bias[c];
"""]
    for t in range(ks * ks):
        L.append(f"    let t{t} = w[{t}u * C4 + c];")
    for sl in range(ks):
        L.append("    " + " ".join(f"var v{sl}_{x} = vec4<f32>(0.0);" for x in range(seg)))

    def load_row(rel, slot, indent):
        """Input row `rel` (an expression: output-relative row, 0 = first padding row) into
        window slot `slot`; zeros outside the map."""
        pad = " " * indent
        out = [pad + "{",
               pad + f"    let iy = i32({rel}) - i32(PAD_T);",
               pad + "    let rok = iy >= 0 && iy < i32(H);",
               pad + "    let row = xbase + u32(max(iy, 0)) * W * C4;"]
        for x in range(seg):
            body = [f"let ix = ix0 + {x};",
                    f"v{slot}_{x} = vec4<f32>(0.0);",
                    "if (rok && ix >= 0 && ix < i32(W)) {",
                    f"    v{slot}_{x} = x[row + u32(ix) * C4];",
                    "}"]
            cond = f"(RX - 1u) * STRIDE + KS > {x}u" if x >= min_seg else None
            out += wrap(cond, body, indent + 4)
        out.append(pad + "}")
        return out

    L.append(f"    // The rows before the first output row's last {st}: input rows 0 .. {ks - st - 1} (from the top padding).")
    for r in range(ks - st):
        L += load_row(f"{r}u", r, 4)
    L.append(f"    for (var oy0 = 0u; oy0 < HO; oy0 += {ks}u) {{")
    for t in range(ks):
        L.append(f"        // Output row oy0 + {t}: load its new input rows, then every tap into every pixel.")
        L.append("        {")
        L.append(f"            let oy = oy0 + {t}u;")
        for ky in range(ks - st, ks):
            L += load_row(f"oy * {st}u + {ky}u", (t * st + ky) % ks, 12)
        for p in range(MAX_RX):
            L.append(f"            var acc{p} = b;")
        for ky in range(ks):
            sl = (t * st + ky) % ks
            for kx in range(ks):
                for p in range(MAX_RX):
                    fma = f"acc{p} = fma(v{sl}_{p * st + kx}, t{ky * ks + kx}, acc{p});"
                    L.append(" " * 12 + fma if p < 4 else " " * 12 + f"if (RX > {p}u) {{ {fma} }}")
        L.append("            if (oy < HO) {")
        L.append("                let ybase = (k * HO + oy) * WO;")
        for p in range(MAX_RX):
            L.append(f"                if (RX > {p}u && ox0 + {p}u < WO) {{")
            L.append(f"                    y[(ybase + ox0 + {p}u) * C4 + c] = act(acc{p});")
            L.append("                }")
        L.append("            }")
        L.append("        }")
    L.append("    }")
    L.append("}")
    return "\n".join(L) + "\n"


