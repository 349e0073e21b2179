// 1x1 convolution as a tiled GEMM over NHWC, vec4 over channels.
//   y[k][m][n] = act(sum_c (x[f][m][c] * s[k][c]) * w[c][n] + b[n]) (+ r[f][m][n]),  f = frames[k]
// m: pixel of the frame, c: input channel, n: output channel; k = workgroup_id.z is the slot in
// this dispatch, f the frame it reads (the gate's compacted index list, or identity).
// Squeeze-excitation is fused: its per-channel scale s is applied where the projection reads x.
// Each workgroup computes a (RM*TY) x (4*TX) tile; each thread RM rows x one vec4 of columns.
// The tile (TX, TK4, workgroup memory, B loads, FMAs) is shaders/gemm_tile.wgsl, appended.

// Storage types: XS of the activations read (x, res), YS of the output (y). The host
// rewrites these two lines to f16 (with `enable f16;`) for f16 storage; arithmetic is f32.
alias XS = f32;
alias YS = f32;

override M: u32;            // pixels per frame
override K4: u32;           // input channels / 4
override N4: u32;           // output channels / 4
override ACT: u32 = 0u;     // 0 none, 1 relu, 2 relu6, 3 silu, 4 sigmoid
override HAS_SCALE: bool = false;
override HAS_RES: bool = false;

@group(0) @binding(0) var<storage, read> x: array<vec4<XS>>;
@group(0) @binding(1) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> scale: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> res: array<vec4<XS>>;
@group(0) @binding(5) var<storage, read> frames: array<u32>;
@group(0) @binding(6) var<storage, read_write> y: array<vec4<YS>>;

fn act(v: vec4<f32>) -> vec4<f32> {
    switch ACT {
        case 1u: { return max(v, vec4<f32>(0.0)); }
        case 2u: { return clamp(v, vec4<f32>(0.0), vec4<f32>(6.0)); }
        case 3u: { return v / (vec4<f32>(1.0) + exp(-v)); }
        case 4u: { return vec4<f32>(1.0) / (vec4<f32>(1.0) + exp(-v)); }
        default: { return v; }
    }
}

@compute @workgroup_size(256)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let tx = tid % TX;
    let ty = tid / TX;
    let m0 = wid.x * TM;
    let n0 = wid.y * TX;
    let k = wid.z;
    let f = frames[k];
    let xbase = f * M * K4;
    var acc: array<vec4<f32>, RM>;
    for (var kt = 0u; kt < K4; kt += TK4) {
        for (var i = tid; i < TM * TK4; i += WG) {
            let r = i / TK4;
            let c = kt + i % TK4;
            var v = vec4<f32>(0.0);
            if (m0 + r < M && c < K4) {
                v = vec4<f32>(x[xbase + (m0 + r) * K4 + c]);
                if (HAS_SCALE) {
                    v = v * scale[k * K4 + c];
                }
            }
            ta[i] = v;
        }
        load_b(tid, kt, n0, K4, N4);
        workgroupBarrier();
        fma_step(tx, ty, &acc);
        workgroupBarrier();
    }
    let n = n0 + tx;
    if (n >= N4) {
        return;
    }
    let b = bias[n];
    for (var r = 0u; r < RM; r++) {
        let m = m0 + ty * RM + r;
        if (m < M) {
            var v = act(acc[r] + b);
            if (HAS_RES) {
                v = v + vec4<f32>(res[(f * M + m) * N4 + n]);
            }
            y[(k * M + m) * N4 + n] = vec4<YS>(v);
        }
    }
}
