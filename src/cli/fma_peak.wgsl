// Peak arithmetic throughput probe: each thread runs ITERS rounds of 16 independent vec4
// FMA chains, then writes one value so the compiler cannot drop the loop.
// FLOPs = threads * ITERS * 16 chains * 4 lanes * 2. The chains are 16 named variables, not
// an array: a function-scope array indexed in a loop the driver does not unroll lives in
// memory (lavapipe measured 33 GFLOP/s that way, against 51 with registers).

override ITERS: u32 = 4096u;
@group(0) @binding(0) var<storage, read> seed: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y: array<vec4<f32>>;
@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    let a = seed[0] + vec4<f32>(f32(i) * 1e-9);
    let b = seed[1];
    var c0 = a + vec4<f32>(0.0 * 1e-3);
    var c1 = a + vec4<f32>(1.0 * 1e-3);
    var c2 = a + vec4<f32>(2.0 * 1e-3);
    var c3 = a + vec4<f32>(3.0 * 1e-3);
    var c4 = a + vec4<f32>(4.0 * 1e-3);
    var c5 = a + vec4<f32>(5.0 * 1e-3);
    var c6 = a + vec4<f32>(6.0 * 1e-3);
    var c7 = a + vec4<f32>(7.0 * 1e-3);
    var c8 = a + vec4<f32>(8.0 * 1e-3);
    var c9 = a + vec4<f32>(9.0 * 1e-3);
    var c10 = a + vec4<f32>(10.0 * 1e-3);
    var c11 = a + vec4<f32>(11.0 * 1e-3);
    var c12 = a + vec4<f32>(12.0 * 1e-3);
    var c13 = a + vec4<f32>(13.0 * 1e-3);
    var c14 = a + vec4<f32>(14.0 * 1e-3);
    var c15 = a + vec4<f32>(15.0 * 1e-3);
    for (var it = 0u; it < ITERS; it++) {
        c0 = fma(c0, b, a);
        c1 = fma(c1, b, a);
        c2 = fma(c2, b, a);
        c3 = fma(c3, b, a);
        c4 = fma(c4, b, a);
        c5 = fma(c5, b, a);
        c6 = fma(c6, b, a);
        c7 = fma(c7, b, a);
        c8 = fma(c8, b, a);
        c9 = fma(c9, b, a);
        c10 = fma(c10, b, a);
        c11 = fma(c11, b, a);
        c12 = fma(c12, b, a);
        c13 = fma(c13, b, a);
        c14 = fma(c14, b, a);
        c15 = fma(c15, b, a);
    }
    y[i] = c0 + c1 + c2 + c3 + c4 + c5 + c6 + c7 + c8 + c9 + c10 + c11 + c12 + c13 + c14 + c15;
}
