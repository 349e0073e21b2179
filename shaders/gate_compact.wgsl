// The GPU-driven gate: from the gate logits of N frames, the compacted list of frames whose
// person probability softmax(logits)[1] is above the threshold, its length K, and the
// indirect dispatch arguments (x, y, K) of every extras/heads launch, so those run over the
// K dispatched frames without a round trip to the host. One thread, frames in order: the list
// is ascending, as the host path builds it.
//   params = (threshold bits, N, then optionally one force flag per frame: a frame whose flag
//   is non-zero is kept whatever its probability); info = (K, frame_0, ..., frame_{K-1})
//   mirrors `frames`.

@group(0) @binding(0) var<storage, read> logits: array<vec4<f32>>;   // [N] (l0, l1, 0, 0)
@group(0) @binding(1) var<storage, read> params: array<u32>;        // threshold bits, N, [force]
@group(0) @binding(2) var<storage, read> dims: array<vec2<u32>>;     // per launch: (x, y)
@group(0) @binding(3) var<storage, read_write> frames: array<u32>;
@group(0) @binding(4) var<storage, read_write> info: array<u32>;
@group(0) @binding(5) var<storage, read_write> args: array<u32>;     // per launch: x, y, z

override LAUNCHES: u32;

@compute @workgroup_size(1)
fn main() {
    let thr = bitcast<f32>(params[0]);
    let n = params[1];
    let flags = arrayLength(&params);
    var k = 0u;
    for (var i = 0u; i < n; i++) {
        let l = logits[i];
        let p = 1.0 / (1.0 + exp(l.x - l.y));
        let forced = 2u + i < flags && params[2u + i] != 0u;
        if (p > thr || forced) {
            frames[k] = i;
            info[1u + k] = i;
            k += 1u;
        }
    }
    info[0] = k;
    for (var j = 0u; j < LAUNCHES; j++) {
        args[3u * j] = dims[j].x;
        args[3u * j + 1u] = dims[j].y;
        args[3u * j + 2u] = k;
    }
}
