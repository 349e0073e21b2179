// Memory-access cost probe for `examples/load_probe.rs`: every thread performs ITERS rounds of
// 8 independent accesses at lane-divergent addresses (a 4 MiB buffer, so L2-resident), of the
// kind KIND selects, and writes one value so that nothing is optimised away.
//   KIND 0: vec4<f32> load   1: f32 load   2: vec4<u32> load of 8 packed f16 + unpack2x16float
//   3: vec4<f32> store       4: subgroupBroadcast of a vec4<f32> (no memory traffic)
//   5: none (the loop and address arithmetic alone, subtracted from the others)
override ITERS: u32 = 256u;
override KIND: u32 = 0u;
const N4: u32 = 262144u;   // vec4 elements in the buffer (4 MiB)

@group(0) @binding(0) var<storage, read> xf: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> xs: array<f32>;
@group(0) @binding(2) var<storage, read> xu: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read_write> y: array<vec4<f32>>;

fn f16x8(u: vec4<u32>) -> vec4<f32> {
    // 8 values; summed pairwise so that all 8 are used.
    return vec4<f32>(unpack2x16float(u.x), unpack2x16float(u.y)) + vec4<f32>(unpack2x16float(u.z), unpack2x16float(u.w));
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(subgroup_invocation_id) lane: u32) {
    let i = gid.x;
    var acc = vec4<f32>(0.0);
    var a = (i * 2654435761u) % N4;
    for (var it = 0u; it < ITERS; it++) {
        for (var j = 0u; j < 8u; j++) {
            let p = (a + j * 4099u) % N4;
            switch KIND {
                case 0u: { acc += xf[p]; }
                case 1u: { acc.x += xs[p * 4u]; }
                case 2u: { acc += f16x8(xu[p]); }
                case 3u: { y[p] = acc + vec4<f32>(f32(j)); }
                case 4u: { acc += subgroupBroadcast(acc + vec4<f32>(f32(j)), 3u); }
                default: { acc += vec4<f32>(f32(p)); }
            }
        }
        a = (a + 8191u) % N4;
    }
    y[i % N4] += acc;
}
