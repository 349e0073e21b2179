// Global average pool over the pixels of each frame, reduced with subgroup operations (for
// adapters with subgroups; pool_mean.wgsl is the fallback and computes the same function).
//   y[k][part][c] = sum_{p in part} x[f][p][c] / HW
// The pixels split into PARTS equal ranges, one workgroup row each (workgroup_id.y); the
// consumer (linear.wgsl with the same PARTS) adds the parts.
// Each subgroup takes one channel vec4 at a time: its lanes sum pixels lane, lane + size, ...
// and subgroupAdd reduces them, so there is no workgroup memory and no barrier. Nothing
// assumes how invocations map to subgroups or how wide they are: channels go to subgroups by
// subgroup_id in a grid-stride loop, which covers every channel whatever the number of
// subgroups per workgroup. A given adapter gives the same result on every run.

// Storage types: XS of the activations read (x, res), YS of the output (y). The host
// rewrites these two lines to f16 (with `enable f16;`) for f16 storage; arithmetic is f32.
alias XS = f32;
alias YS = f32;

override HW: u32;
override C4: u32;
override PARTS: u32 = 1u;   // pixel ranges, one workgroup row each

@group(0) @binding(0) var<storage, read> x: array<vec4<XS>>;
@group(0) @binding(1) var<storage, read> frames: array<u32>;
@group(0) @binding(2) var<storage, read_write> y: array<vec4<YS>>;

@compute @workgroup_size(64)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(subgroup_id) sg: u32,
    @builtin(num_subgroups) nsg: u32,
    @builtin(subgroup_invocation_id) lane: u32,
    @builtin(subgroup_size) size: u32,
) {
    let k = wid.z;
    let xbase = frames[k] * HW * C4;
    let chunk = (HW + PARTS - 1u) / PARTS;
    let p0 = wid.y * chunk;
    let p1 = min(HW, p0 + chunk);
    // c is uniform over the subgroup, so every lane reaches subgroupAdd.
    for (var c = wid.x * nsg + sg; c < C4; c += nwg.x * nsg) {
        var s = vec4<f32>(0.0);
        for (var p = p0 + lane; p < p1; p += size) {
            s += vec4<f32>(x[xbase + p * C4 + c]);
        }
        let total = subgroupAdd(s);
        if (lane == 0u) {
            y[(k * PARTS + wid.y) * C4 + c] = vec4<YS>(total / f32(HW));
        }
    }
}
