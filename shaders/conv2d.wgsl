// Dense KHxKW convolution over NHWC input (stem, SSD extras and detection heads) as an
// implicit GEMM: rows are output pixels, K runs over (ky, kx, vec4 of input channels), columns
// are output channels, and the A tile is gathered from x (im2col on the fly) into workgroup
// memory, as the 1x1 kernel (pointwise.wgsl) loads its A tile.
//   y[k][p][co] = act(b[co] + sum_{ky,kx,ci} x[f][iy][ix][ci] * w[ky][kx][ci][co])
// Each workgroup computes a (RM*TY) x (4*TX) tile; each thread RM pixels x one vec4 of columns.
// The tile (TX, TK4, workgroup memory, B loads, FMAs) is shaders/gemm_tile.wgsl, appended.
// The output is written as scalars with free strides so the heads can write straight into
// torchvision's [frame, anchor, value] order at their level's anchor offset:
//   y[k * OUT_FRAME + OUT_OFFSET + p * OUT_PIX + co]                      co <  SPLIT
//   y[k * OUT_FRAME + OUT2_OFFSET + p * OUT2_PIX + co - SPLIT]            co >= SPLIT
// (one launch computes both heads of a level: box regression, then class logits).

// Storage types: XS of the activations read (x, res), YS of the output (y). The host
// rewrites these two lines to f16 (with `enable f16;`) for f16 storage; arithmetic is f32.
alias XS = f32;
alias YS = f32;

override H: u32;
override W: u32;
override C4: u32;           // input channels / 4
override HO: u32;
override WO: u32;
override KH: u32;
override KW: u32;
override STRIDE: u32;
override PAD_T: u32;
override PAD_L: u32;
override CO: u32;           // output channels (exact)
override ACT: u32 = 0u;
override OUT_FRAME: u32;    // floats per frame slot in y
override OUT_OFFSET: u32 = 0u;
override OUT_PIX: u32;      // floats per output pixel in y
override SPLIT: u32 = 4294967295u;  // first output channel of the second region (none by default)
override OUT2_OFFSET: u32 = 0u;
override OUT2_PIX: u32 = 0u;

@group(0) @binding(0) var<storage, read> x: array<vec4<XS>>;
@group(0) @binding(1) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> frames: array<u32>;
@group(0) @binding(4) var<storage, read_write> y: array<YS>;

fn act(v: vec4<f32>) -> vec4<f32> {
    switch ACT {
        case 1u: { return max(v, vec4<f32>(0.0)); }
        case 2u: { return clamp(v, vec4<f32>(0.0), vec4<f32>(6.0)); }
        case 3u: { return v / (vec4<f32>(1.0) + exp(-v)); }
        default: { return v; }
    }
}

// The A element of output pixel p and K index c (tap c / C4, input vec4 c % C4), zero in the
// padding.
fn gather(xbase: u32, p: u32, c: u32) -> vec4<f32> {
    let tap = c / C4;
    let iy = i32((p / WO) * STRIDE + tap / KW) - i32(PAD_T);
    let ix = i32((p % WO) * STRIDE + tap % KW) - i32(PAD_L);
    if (iy < 0 || iy >= i32(H) || ix < 0 || ix >= i32(W)) {
        return vec4<f32>(0.0);
    }
    return vec4<f32>(x[xbase + (u32(iy) * W + u32(ix)) * C4 + c % C4]);
}

@compute @workgroup_size(256)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let m = HO * WO;
    let k4 = KH * KW * C4;
    let n4 = (CO + 3u) / 4u;
    let tx = tid % TX;
    let ty = tid / TX;
    let m0 = wid.x * TM;
    let n0 = wid.y * TX;
    let k = wid.z;
    let xbase = frames[k] * H * W * C4;
    var acc: array<vec4<f32>, RM>;
    for (var kt = 0u; kt < k4; kt += TK4) {
        for (var i = tid; i < TM * TK4; i += WG) {
            let r = i / TK4;
            let c = kt + i % TK4;
            var v = vec4<f32>(0.0);
            if (m0 + r < m && c < k4) {
                v = gather(xbase, m0 + r, c);
            }
            ta[i] = v;
        }
        load_b(tid, kt, n0, k4, n4);
        workgroupBarrier();
        fma_step(tx, ty, &acc);
        workgroupBarrier();
    }
    let n = n0 + tx;
    if (n >= n4) {
        return;
    }
    for (var r = 0u; r < RM; r++) {
        let p = m0 + ty * RM + r;
        if (p >= m) {
            continue;
        }
        let o = act(acc[r] + bias[n]);
        for (var j = 0u; j < 4u; j++) {
            let c = n * 4u + j;
            if (c < CO) {
                var at = k * OUT_FRAME + OUT_OFFSET + p * OUT_PIX + c;
                if (c >= SPLIT) {
                    at = k * OUT_FRAME + OUT2_OFFSET + p * OUT2_PIX + (c - SPLIT);
                }
                y[at] = YS(o[j]);
            }
        }
    }
}
