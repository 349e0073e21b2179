// The GPU-driven gate: from the logits of a gate over a list of slots, the compacted list of
// the frames whose person probability softmax(logits)[1] is above the threshold, their slots,
// the count K, and the indirect dispatch arguments (x, y, K) of every launch that runs over
// them, so those need no round trip to the host. One thread, slots in order: the lists are
// ascending, as the host path builds them.
//   params = (threshold bits, N, then optionally one force flag per frame: a frame whose flag
//   is non-zero is kept whatever its probability);
//   source = (count, frame of slot 0, frame of slot 1, ...): the slots holding logits (at most
//   N of them are read) and their frames: the early gate's `info` for the gate after it, an
//   identity list for a gate over every frame;
//   info = (K, frame_0, ..., frame_{K-1}) mirrors `frames` for the host.

@group(0) @binding(0) var<storage, read> logits: array<vec4<f32>>;   // per slot (l0, l1, 0, 0)
@group(0) @binding(1) var<storage, read> params: array<u32>;        // threshold bits, N, [force]
@group(0) @binding(2) var<storage, read> dims: array<vec2<u32>>;     // per launch: (x, y)
@group(0) @binding(3) var<storage, read> source: array<u32>;        // count, frame per slot
@group(0) @binding(4) var<storage, read_write> frames: array<u32>;  // kept frames
@group(0) @binding(5) var<storage, read_write> slots: array<u32>;   // their slots
@group(0) @binding(6) var<storage, read_write> info: array<u32>;
@group(0) @binding(7) var<storage, read_write> args: array<u32>;     // per launch: x, y, z

override LAUNCHES: u32;

@compute @workgroup_size(1)
fn main() {
    let thr = bitcast<f32>(params[0]);
    let n = min(params[1], source[0]);
    let flags = arrayLength(&params);
    var k = 0u;
    for (var s = 0u; s < n; s++) {
        let l = logits[s];
        let p = 1.0 / (1.0 + exp(l.x - l.y));
        let f = source[1u + s];
        let forced = 2u + f < flags && params[2u + f] != 0u;
        if (p > thr || forced) {
            frames[k] = f;
            slots[k] = s;
            info[1u + k] = f;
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
