// Dense KHxKW convolution over NHWC input (stem, SSD extras and detection heads), one thread
// per (output pixel, vec4 of output channels), accumulating over taps and input channels.
//   y[k][p][co] = act(b[co] + sum_{ky,kx,ci} x[f][iy][ix][ci] * w[ky][kx][ci][co])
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

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let co4n = (CO + 3u) / 4u;
    let i = gid.x;
    if (i >= HO * WO * co4n) {
        return;
    }
    let co4 = i % co4n;
    let p = i / co4n;
    let ox = p % WO;
    let oy = p / WO;
    let k = gid.z;
    let xbase = frames[k] * H * W * C4;
    var acc = bias[co4];
    for (var ky = 0u; ky < KH; ky++) {
        let iy = i32(oy * STRIDE + ky) - i32(PAD_T);
        if (iy < 0 || iy >= i32(H)) {
            continue;
        }
        for (var kx = 0u; kx < KW; kx++) {
            let ix = i32(ox * STRIDE + kx) - i32(PAD_L);
            if (ix < 0 || ix >= i32(W)) {
                continue;
            }
            let xrow = xbase + (u32(iy) * W + u32(ix)) * C4;
            let wrow = (ky * KW + kx) * C4 * 4u;
            for (var ci = 0u; ci < C4; ci++) {
                let v = vec4<f32>(x[xrow + ci]);
                let wb = (wrow + ci * 4u) * co4n + co4;
                acc = fma(vec4<f32>(v.x), w[wb], acc);
                acc = fma(vec4<f32>(v.y), w[wb + co4n], acc);
                acc = fma(vec4<f32>(v.z), w[wb + 2u * co4n], acc);
                acc = fma(vec4<f32>(v.w), w[wb + 3u * co4n], acc);
            }
        }
    }
    let o = act(acc);
    for (var j = 0u; j < 4u; j++) {
        let c = co4 * 4u + j;
        if (c < CO) {
            var at = k * OUT_FRAME + OUT_OFFSET + p * OUT_PIX + c;
            if (c >= SPLIT) {
                at = k * OUT_FRAME + OUT2_OFFSET + p * OUT2_PIX + (c - SPLIT);
            }
            y[at] = YS(o[j]);
        }
    }
}
