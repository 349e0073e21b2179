// 1x1 convolution as a tiled GEMM over NHWC, vec4 over channels.
//   y[k][m][n] = act(sum_c (x[f][m][c] * s[k][c]) * w[c][n] + b[n]) (+ r[f][m][n]),  f = frames[k]
// m: pixel of the frame, c: input channel, n: output channel; k = workgroup_id.z is the slot in
// this dispatch, f the frame it reads (the gate's compacted index list, or identity).
// Squeeze-excitation is fused: its per-channel scale s is applied where the projection reads x.
// Each workgroup computes a (RM*TY) x (4*TX) tile; each thread RM rows x one vec4 of columns.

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
override TX: u32 = 16u;     // vec4 columns per workgroup
override TK4: u32 = 4u;     // vec4 of K per step
const RM: u32 = 4u;         // rows per thread
const WG: u32 = 256u;
override TY: u32 = WG / TX;
override TM: u32 = RM * TY;

@group(0) @binding(0) var<storage, read> x: array<vec4<XS>>;
@group(0) @binding(1) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> scale: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> res: array<vec4<XS>>;
@group(0) @binding(5) var<storage, read> frames: array<u32>;
@group(0) @binding(6) var<storage, read_write> y: array<vec4<YS>>;

var<workgroup> ta: array<vec4<f32>, TM * TK4>;
var<workgroup> tb: array<vec4<f32>, TK4 * 4u * TX>;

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
        for (var i = tid; i < TK4 * 4u * TX; i += WG) {
            let r = kt * 4u + i / TX;
            let c = n0 + i % TX;
            var v = vec4<f32>(0.0);
            if (r < K4 * 4u && c < N4) {
                v = w[r * N4 + c];
            }
            tb[i] = v;
        }
        workgroupBarrier();
        for (var c = 0u; c < TK4; c++) {
            let b0 = tb[(c * 4u + 0u) * TX + tx];
            let b1 = tb[(c * 4u + 1u) * TX + tx];
            let b2 = tb[(c * 4u + 2u) * TX + tx];
            let b3 = tb[(c * 4u + 3u) * TX + tx];
            for (var r = 0u; r < RM; r++) {
                let a = ta[(ty * RM + r) * TK4 + c];
                acc[r] = fma(vec4<f32>(a.x), b0, acc[r]);
                acc[r] = fma(vec4<f32>(a.y), b1, acc[r]);
                acc[r] = fma(vec4<f32>(a.z), b2, acc[r]);
                acc[r] = fma(vec4<f32>(a.w), b3, acc[r]);
            }
        }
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
