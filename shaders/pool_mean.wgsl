// Global average pool over the pixels of each frame (squeeze-excitation and gate), NHWC vec4.
//   y[k][part][c] = sum_{p in part} x[f][p][c] / HW
// The pixels split into PARTS equal ranges, one workgroup row each (workgroup_id.y), so a large
// map spreads over many workgroups; the consumer (linear.wgsl with the same PARTS) adds the
// parts. A workgroup covers TC vec4 channels with TR partial sums each, then reduces in a
// fixed order, so the result is the same on every run.

// Storage types: XS of the activations read (x, res), YS of the output (y). The host
// rewrites these two lines to f16 (with `enable f16;`) for f16 storage; arithmetic is f32.
alias XS = f32;
alias YS = f32;

override HW: u32;
override C4: u32;
override TC: u32 = 64u;     // vec4 channels per workgroup (TC * TR = 256)
override TR: u32 = 4u;      // partial sums per channel, a power of two
override PARTS: u32 = 1u;   // pixel ranges, one workgroup row each

@group(0) @binding(0) var<storage, read> x: array<vec4<XS>>;
@group(0) @binding(1) var<storage, read> frames: array<u32>;
@group(0) @binding(2) var<storage, read_write> y: array<vec4<YS>>;

var<workgroup> part: array<vec4<f32>, 256>;

@compute @workgroup_size(256)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) tid: u32) {
    let lc = tid % TC;
    let r = tid / TC;
    let c = wid.x * TC + lc;
    let k = wid.z;
    let xbase = frames[k] * HW * C4;
    let chunk = (HW + PARTS - 1u) / PARTS;
    let p0 = wid.y * chunk;
    let p1 = min(HW, p0 + chunk);
    var s = vec4<f32>(0.0);
    if (c < C4 && r < TR) {
        for (var p = p0 + r; p < p1; p += TR) {
            s += vec4<f32>(x[xbase + p * C4 + c]);
        }
    }
    part[tid] = s;
    workgroupBarrier();
    for (var stride = TR / 2u; stride > 0u; stride /= 2u) {
        if (r < stride) {
            part[tid] += part[tid + stride * TC];
        }
        workgroupBarrier();
    }
    if (r == 0u && c < C4) {
        y[(k * PARTS + wid.y) * C4 + c] = vec4<YS>(part[tid] / f32(HW));
    }
}
