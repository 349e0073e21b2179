// Normalise and resize to OHxOW exactly as torchvision's GeneralizedRCNNTransform:
// (rgb/255 - mean)/std, then bilinear interpolation with align_corners=False.
// The host gathers, for every output pixel, the four source pixels the interpolation reads
// (so the upload is bounded whatever the input size), side by side so that one vec4 load
// brings them (on lavapipe every load is a loop over the lanes, whatever its width), and the
// row and column weights:
//   px[k][oy][ox][2*a + b] = RGBA8 pixel (row_a(oy), col_b(ox)),   a, b in {0, 1}
//   lam[k][oy] = row weight lambda1,  lam[k][OH + ox] = column weight lambda1
// y is NHWC with 4 channels, the 4th zero.

// Storage types: XS of the activations read (x, res), YS of the output (y). The host
// rewrites these two lines to f16 (with `enable f16;`) for f16 storage; arithmetic is f32.
alias XS = f32;
alias YS = f32;

override OH: u32 = 300u;
override OW: u32 = 300u;
override MEAN_R: f32 = 0.485;
override MEAN_G: f32 = 0.456;
override MEAN_B: f32 = 0.406;
override STD_R: f32 = 0.229;
override STD_G: f32 = 0.224;
override STD_B: f32 = 0.225;

@group(0) @binding(0) var<storage, read> px: array<vec4<u32>>;
@group(0) @binding(1) var<storage, read> lam: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<vec4<YS>>;

fn normalise(u: u32) -> vec3<f32> {
    let rgb = vec3<f32>(f32(u & 255u), f32((u >> 8u) & 255u), f32((u >> 16u) & 255u)) / 255.0;
    return (rgb - vec3<f32>(MEAN_R, MEAN_G, MEAN_B)) / vec3<f32>(STD_R, STD_G, STD_B);
}

@compute @workgroup_size(16, 16)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let ox = gid.x;
    let oy = gid.y;
    let k = gid.z;
    if (ox >= OW || oy >= OH) {
        return;
    }
    let h1 = lam[k * (OH + OW) + oy];
    let w1 = lam[k * (OH + OW) + OH + ox];
    let h0 = 1.0 - h1;
    let w0 = 1.0 - w1;
    let q = px[(k * OH + oy) * OW + ox];
    let v00 = normalise(q.x);
    let v01 = normalise(q.y);
    let v10 = normalise(q.z);
    let v11 = normalise(q.w);
    let v = h0 * (w0 * v00 + w1 * v01) + h1 * (w0 * v10 + w1 * v11);
    y[(k * OH + oy) * OW + ox] = vec4<YS>(vec4<f32>(v, 0.0));
}
