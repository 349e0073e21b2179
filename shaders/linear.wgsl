// Fully connected layer on per-frame vectors (squeeze-excitation fc1/fc2, gate classifier).
//   y[k][o] = act(b[o] + dot(sum_j x[k][j][:], w[o][:]))   for o < O;  0 for O <= o < OUT_STRIDE
// x holds PARTS vectors per slot, added as they are read: a pool's parts (pool_mean.wgsl).
// A workgroup covers 8 outputs with 8 lanes each splitting the input; the lanes' partial sums
// are added in a fixed order, so results are the same on every run.

override I4: u32;           // inputs / 4
override O: u32;            // outputs
override OUT_STRIDE: u32;   // floats per slot in y (O rounded up to 4)
override ACT: u32 = 0u;     // 0 none, 1 relu, 2 relu6, 3 silu, 4 sigmoid
override PARTS: u32 = 1u;   // input vectors per slot, summed

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

var<workgroup> part: array<f32, 64>;

fn act(v: f32) -> f32 {
    switch ACT {
        case 1u: { return max(v, 0.0); }
        case 2u: { return clamp(v, 0.0, 6.0); }
        case 3u: { return v / (1.0 + exp(-v)); }
        case 4u: { return 1.0 / (1.0 + exp(-v)); }
        default: { return v; }
    }
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let lane = tid % 8u;
    let o = wid.x * 8u + tid / 8u;
    let k = wid.z;
    var acc = 0.0;
    if (o < O) {
        for (var i = lane; i < I4; i += 8u) {
            var v = vec4<f32>(0.0);
            for (var j = 0u; j < PARTS; j++) {
                v += x[(k * PARTS + j) * I4 + i];
            }
            acc += dot(v, w[o * I4 + i]);
        }
    }
    part[tid] = acc;
    workgroupBarrier();
    if (lane == 0u && o < OUT_STRIDE) {
        var s = 0.0;
        for (var j = 0u; j < 8u; j++) {
            s += part[tid + j];
        }
        y[k * OUT_STRIDE + o] = select(0.0, act(s + bias[min(o, O - 1u)]), o < O);
    }
}
