// Normalise and resize to OHxOW exactly as torchvision's GeneralizedRCNNTransform:
// (rgb/255 - mean)/std, then bilinear interpolation with align_corners=False.
// The host gathers, for every output row and column, the two source rows/columns the
// interpolation reads (so the upload is bounded whatever the input size) and their weights:
//   px[k][2*oy + a][2*ox + b] = RGBA8 pixel (row_a(oy), col_b(ox)),   a, b in {0, 1}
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

@group(0) @binding(0) var<storage, read> px: array<u32>;
@group(0) @binding(1) var<storage, read> lam: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<vec4<YS>>;

fn load(k: u32, r: u32, c: u32) -> vec3<f32> {
    let u = px[(k * 2u * OH + r) * 2u * OW + c];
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
    let v00 = load(k, 2u * oy, 2u * ox);
    let v01 = load(k, 2u * oy, 2u * ox + 1u);
    let v10 = load(k, 2u * oy + 1u, 2u * ox);
    let v11 = load(k, 2u * oy + 1u, 2u * ox + 1u);
    let v = h0 * (w0 * v00 + w1 * v01) + h1 * (w0 * v10 + w1 * v11);
    y[(k * OH + oy) * OW + ox] = vec4<YS>(vec4<f32>(v, 0.0));
}
