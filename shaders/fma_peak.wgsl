// Peak arithmetic throughput probe: each thread runs ITERS rounds of 16 independent vec4
// FMA chains (enough independent work to fill pipelines), then writes one value so the
// compiler cannot drop the loop. FLOPs = threads * ITERS * 16 chains * 4 lanes * 2.

override ITERS: u32 = 4096u;

@group(0) @binding(0) var<storage, read> seed: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> y: array<vec4<f32>>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    let a = seed[0] + vec4<f32>(f32(i) * 1e-9);
    let b = seed[1];
    var acc: array<vec4<f32>, 16>;
    for (var j = 0u; j < 16u; j++) {
        acc[j] = a + vec4<f32>(f32(j) * 1e-3);
    }
    for (var it = 0u; it < ITERS; it++) {
        for (var j = 0u; j < 16u; j++) {
            acc[j] = fma(acc[j], b, a);
        }
    }
    var s = vec4<f32>(0.0);
    for (var j = 0u; j < 16u; j++) {
        s += acc[j];
    }
    y[i] = s;
}
