// Depthwise KSxKS convolution over NHWC, one thread per (output pixel, vec4 of channels).
//   y[k][oy][ox][c] = act(b[c] + sum_{ky,kx} x[f][oy*S-PT+ky][ox*S-PL+kx][c] * w[ky][kx][c])
// Zero padding outside the image; PT/PL allow the asymmetric "SAME" padding of TF checkpoints.

// Storage types: XS of the activations read (x, res), YS of the output (y). The host
// rewrites these two lines to f16 (with `enable f16;`) for f16 storage; arithmetic is f32.
alias XS = f32;
alias YS = f32;

override H: u32;
override W: u32;
override C4: u32;
override HO: u32;
override WO: u32;
override KS: u32;
override STRIDE: u32;
override PAD_T: u32;
override PAD_L: u32;
override ACT: u32 = 0u;

@group(0) @binding(0) var<storage, read> x: array<vec4<XS>>;
@group(0) @binding(1) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> frames: array<u32>;
@group(0) @binding(4) var<storage, read_write> y: array<vec4<YS>>;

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
    let i = gid.x;
    if (i >= HO * WO * C4) {
        return;
    }
    let c = i % C4;
    let p = i / C4;
    let ox = p % WO;
    let oy = p / WO;
    let k = gid.z;
    let xbase = frames[k] * H * W * C4;
    var acc = bias[c];
    for (var ky = 0u; ky < KS; ky++) {
        let iy = i32(oy * STRIDE + ky) - i32(PAD_T);
        if (iy < 0 || iy >= i32(H)) {
            continue;
        }
        for (var kx = 0u; kx < KS; kx++) {
            let ix = i32(ox * STRIDE + kx) - i32(PAD_L);
            if (ix < 0 || ix >= i32(W)) {
                continue;
            }
            acc = fma(vec4<f32>(x[xbase + (u32(iy) * W + u32(ix)) * C4 + c]), w[(ky * KS + kx) * C4 + c], acc);
        }
    }
    y[(k * HO * WO + p) * C4 + c] = vec4<YS>(act(acc));
}
