// Fully connected layer on per-frame vectors (squeeze-excitation fc1/fc2, gate classifier).
//   y[k][o] = act(b[o] + dot(x[k][:], w[o][:]))      for o < O;  0 for O <= o < OUT_STRIDE
// One thread per (output, slot); x rows are vec4-padded with zeros.

override I4: u32;           // inputs / 4
override O: u32;            // outputs
override OUT_STRIDE: u32;   // floats per slot in y (O rounded up to 4)
override ACT: u32 = 0u;     // 0 none, 1 relu, 2 relu6, 3 silu, 4 sigmoid

@group(0) @binding(0) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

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
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let o = gid.x;
    let k = gid.z;
    if (o >= OUT_STRIDE) {
        return;
    }
    if (o >= O) {
        y[k * OUT_STRIDE + o] = 0.0;
        return;
    }
    var acc = 0.0;
    for (var i = 0u; i < I4; i++) {
        acc += dot(x[k * I4 + i], w[o * I4 + i]);
    }
    y[k * OUT_STRIDE + o] = act(acc + bias[o]);
}
