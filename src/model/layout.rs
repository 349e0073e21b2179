//! Weight layouts: torch tensors rearranged into the orders the kernels read.

use crate::kernels::pad4;

/// torch conv weight `[cout][cin][kh][kw]` -> `[(ky*kw + kx)*pad4(cin) + ci][pad4(cout)]`.
pub fn gemm_layout(w: &[f32], cout: u32, cin: u32, kh: u32, kw: u32) -> Vec<f32> {
    let (cout, cin, kh, kw) = (cout as usize, cin as usize, kh as usize, kw as usize);
    let (cip, cop) = (pad4(cin as u32) as usize, pad4(cout as u32) as usize);
    let mut out = vec![0f32; kh * kw * cip * cop];
    for co in 0..cout {
        for ci in 0..cin {
            for ky in 0..kh {
                for kx in 0..kw {
                    out[((ky * kw + kx) * cip + ci) * cop + co] = w[((co * cin + ci) * kh + ky) * kw + kx];
                }
            }
        }
    }
    out
}

/// torch depthwise weight `[c][1][k][k]` -> `[ky*k + kx][pad4(c)]`.
pub fn depthwise_layout(w: &[f32], c: u32, k: u32) -> Vec<f32> {
    let (c, k) = (c as usize, k as usize);
    let cp = pad4(c as u32) as usize;
    let mut out = vec![0f32; k * k * cp];
    for ch in 0..c {
        for t in 0..k * k {
            out[t * cp + ch] = w[ch * k * k + t];
        }
    }
    out
}

/// torch linear weight `[o][i]` -> `[o][pad4(i)]`.
pub fn linear_layout(w: &[f32], o: u32, i: u32) -> Vec<f32> {
    let (o, i) = (o as usize, i as usize);
    let ip = pad4(i as u32) as usize;
    let mut out = vec![0f32; o * ip];
    for r in 0..o {
        out[r * ip..r * ip + i].copy_from_slice(&w[r * i..(r + 1) * i]);
    }
    out
}

pub fn pad_vec(v: &[f32], n: usize) -> Vec<f32> {
    let mut out = v.to_vec();
    out.resize(n, 0.0);
    out
}
