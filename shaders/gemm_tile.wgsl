
// ---- shaders/gemm_tile.wgsl: the tiled family's GEMM tile, appended at build time to the
// kernels that use it (pointwise.wgsl, conv2d.wgsl; `shader_file!` in src/kernels/mod.rs). The
// kernel declares the weights `w` ([K][n4] vec4) and fills `ta`, a TM x TK4 vec4 tile of A;
// `load_b` fills the matching (4 * TK4) x TX vec4 tile of w, and `fma_step` adds the product of
// the two tiles to each thread's RM rows x one vec4 column.
override TX: u32 = 16u;     // vec4 columns per workgroup
override TK4: u32 = 4u;     // vec4 of K per step
const RM: u32 = 4u;         // rows per thread
const WG: u32 = 256u;
override TY: u32 = WG / TX;
override TM: u32 = RM * TY;

var<workgroup> ta: array<vec4<f32>, TM * TK4>;
var<workgroup> tb: array<vec4<f32>, TK4 * 4u * TX>;

// Rows kt * 4 .. (kt + TK4) * 4 and vec4 columns n0 .. n0 + TX of w, zero past k4 * 4 x n4.
fn load_b(tid: u32, kt: u32, n0: u32, k4: u32, n4: u32) {
    for (var i = tid; i < TK4 * 4u * TX; i += WG) {
        let r = kt * 4u + i / TX;
        let c = n0 + i % TX;
        var v = vec4<f32>(0.0);
        if (r < k4 * 4u && c < n4) {
            v = w[r * n4 + c];
        }
        tb[i] = v;
    }
}

// acc[r] += ta[ty * RM + r][:] x tb[:][tx] for the thread at column tx, row block ty.
fn fma_step(tx: u32, ty: u32, acc: ptr<function, array<vec4<f32>, RM>>) {
    for (var c = 0u; c < TK4; c++) {
        let b0 = tb[(c * 4u + 0u) * TX + tx];
        let b1 = tb[(c * 4u + 1u) * TX + tx];
        let b2 = tb[(c * 4u + 2u) * TX + tx];
        let b3 = tb[(c * 4u + 3u) * TX + tx];
        for (var r = 0u; r < RM; r++) {
            let a = ta[(ty * RM + r) * TK4 + c];
            (*acc)[r] = fma(vec4<f32>(a.x), b0, (*acc)[r]);
            (*acc)[r] = fma(vec4<f32>(a.y), b1, (*acc)[r]);
            (*acc)[r] = fma(vec4<f32>(a.z), b2, (*acc)[r]);
            (*acc)[r] = fma(vec4<f32>(a.w), b3, (*acc)[r]);
        }
    }
}
