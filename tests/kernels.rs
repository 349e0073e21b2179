//! Each kernel against a naive f64 reference, over random shapes and over every layer shape of
//! the real model (taken from the graph built from synth-v1 weights), with frame gathering
//! through the index buffer.
//!
//! Tolerance: for an output computed from terms t_i (products and bias), the GPU value before
//! the activation may differ from the f64 reference by 1e-5 * sum |t_i| + 1e-6 (f32
//! accumulation); after the activation by 1.2x that plus 2e-6 relative (exp/div in f32).
//!
//! f16 storage: the reference reads the f16-rounded inputs the kernel reads, and an f16 output
//! may differ by one more rounding: tol + 2^-11 * (|v| + tol) + 2^-25 (round to nearest f16,
//! subnormals included). Arithmetic is f32 in both, so nothing else changes.
//!
//! Cost: each check compiles one pipeline (lavapipe takes each unrolled kernel through LLVM),
//! which dominates the run. By default a random-shape sweep gives each kernel variant its
//! share of the shapes (see [`takes`]) and a real layer shape shared by several configs is
//! checked once; `GATED_SSD_LONG_TESTS=1` runs the long sweeps: every variant on every shape.

mod common;

use common::{leased_ctx as ctx, SplitMix64};
use gated_ssd::kernels::{
    pad4, pool_parts, run_kernel_typed, Act, Conv2d, Depthwise, DepthwiseProject, Dtype, ExpandDepthwise, ExpandDwFile,
    Kernel, KernelProfile, Linear, Pointwise, PoolMean, Preprocess, Storage, Variant,
};

struct Rng(SplitMix64);

impl Rng {
    fn new(seed: u64) -> Self {
        Rng(SplitMix64(seed))
    }
    fn f(&mut self) -> f32 {
        self.0.symmetric()
    }
    fn below(&mut self, n: u32) -> u32 {
        (self.0.next() % n as u64) as u32
    }
    /// NHWC vec4-padded tensor with zeros in the padded channels.
    fn padded(&mut self, frames: usize, pixels: usize, c: u32, scale: f32) -> Vec<f32> {
        let cp = pad4(c) as usize;
        let mut v = vec![0f32; frames * pixels * cp];
        for p in 0..frames * pixels {
            for ch in 0..c as usize {
                v[p * cp + ch] = self.f() * scale;
            }
        }
        v
    }
}

thread_local! {
    /// Kernel launches of the test running on this thread, by shader: count and seconds (one
    /// pipeline compiled each: the main cost on a CPU adapter).
    static LAUNCHES: std::cell::RefCell<std::collections::BTreeMap<String, (u32, f64)>> =
        const { std::cell::RefCell::new(std::collections::BTreeMap::new()) };
}

/// Run `kernel` through the engine's pipeline path (`run_kernel_typed`), counted for [`Cost`].
fn launch(kernel: &Kernel, st: Storage, inputs: &[&[u8]], out_bytes: usize, slots: u32) -> gated_ssd::Result<Vec<u8>> {
    let t = std::time::Instant::now();
    let out = run_kernel_typed(&ctx(), kernel, st, inputs, out_bytes, slots);
    count(&kernel.shader().name(), t);
    out
}

fn count(shader: &str, since: std::time::Instant) {
    LAUNCHES.with(|m| {
        let mut m = m.borrow_mut();
        let e = m.entry(shader.to_string()).or_default();
        *e = (e.0 + 1, e.1 + since.elapsed().as_secs_f64());
    });
}

/// Printed when a test ends (`--nocapture` shows it): its kernel launches by shader, its time
/// and the pipelines compiled so far (a launch whose pipeline an earlier one compiled reuses
/// it), so a change to a sweep sees its cost.
struct Cost(std::time::Instant);

impl Cost {
    fn start() -> Self {
        LAUNCHES.with(|m| m.borrow_mut().clear());
        Cost(std::time::Instant::now())
    }
}

impl Drop for Cost {
    fn drop(&mut self) {
        let name = std::thread::current().name().unwrap_or("test").to_string();
        let by_shader = LAUNCHES.with(|m| {
            let m = m.borrow();
            let n: u32 = m.values().map(|v| v.0).sum();
            let list: Vec<String> = m.iter().map(|(s, (c, t))| format!("{s} {c} ({t:.1} s)")).collect();
            format!("{n} kernel launches: {}", list.join(", "))
        });
        let compiled = gated_ssd::kernels::pipelines_compiled();
        eprintln!(
            "cost: {name}: {:.1} s, {by_shader} ({compiled} pipelines compiled in this binary so far)",
            self.0.elapsed().as_secs_f64()
        );
    }
}

fn bytes(v: &[f32]) -> &[u8] {
    bytemuck::cast_slice(v)
}

fn to_f32(b: &[u8]) -> Vec<f32> {
    bytemuck::cast_slice(b).to_vec()
}

/// The bytes of `v` stored as `d`, and the values the kernel will actually read.
fn stored(v: &[f32], d: Dtype) -> (Vec<u8>, Vec<f32>) {
    match d {
        Dtype::F32 => (bytes(v).to_vec(), v.to_vec()),
        Dtype::F16 => {
            let h: Vec<half::f16> = v.iter().map(|&x| half::f16::from_f32(x)).collect();
            (bytemuck::cast_slice(&h).to_vec(), h.iter().map(|x| x.to_f32()).collect())
        }
    }
}

/// Output bytes of `n` values stored as `d`, as f32.
fn load(b: &[u8], n: usize, d: Dtype) -> Vec<f32> {
    match d {
        Dtype::F32 => to_f32(&b[..n * 4]),
        Dtype::F16 => b[..n * 2].chunks_exact(2).map(|h| half::f16::from_le_bytes([h[0], h[1]]).to_f32()).collect(),
    }
}

/// (reference value, tolerance) per output.
struct Expect {
    v: Vec<f64>,
    tol: Vec<f64>,
}

impl Expect {
    fn zeros(n: usize) -> Self {
        Expect { v: vec![0.0; n], tol: vec![0.0; n] }
    }
    fn set(&mut self, i: usize, pre: f64, abs_sum: f64, act: Act) {
        let tol_pre = 1e-5 * abs_sum + 1e-6;
        let post = act.apply(pre);
        self.v[i] = post;
        self.tol[i] = 1.2 * tol_pre + 2e-6 * post.abs();
    }
    /// Widen the tolerances for an output stored as `d` (one more rounding, see the top).
    fn stored_as(mut self, d: Dtype) -> Self {
        if d == Dtype::F16 {
            for (t, v) in self.tol.iter_mut().zip(&self.v) {
                *t += (v.abs() + *t) / 2048.0 + 2f64.powi(-25);
            }
        }
        self
    }

    fn check(&self, what: &str, got: &[f32]) {
        assert_eq!(got.len(), self.v.len(), "{what}: output length");
        let mut worst = (0.0f64, 0usize);
        for (i, (&g, (&v, &t))) in got.iter().zip(self.v.iter().zip(&self.tol)).enumerate() {
            let d = (g as f64 - v).abs();
            assert!(d <= t, "{what}: output {i}: gpu {g} vs reference {v} (|d| {d:.3e} > tol {t:.3e})");
            if t > 0.0 && d / t > worst.0 {
                worst = (d / t, i);
            }
        }
    }
}

fn frame_list(rng: &mut Rng, frames: u32, slots: u32) -> Vec<u32> {
    // A gather that is not the identity: slot k reads frame (k * 2 + offset) % frames.
    let off = rng.below(frames);
    (0..slots).map(|k| (k * 2 + off) % frames).collect()
}

fn check_pointwise(p: &Pointwise, st: Storage, frames: u32, slots: u32, seed: u64) {
    let mut rng = Rng::new(seed);
    let (m, k4, n4) = (p.m as usize, pad4(p.k) as usize, pad4(p.n) as usize);
    let (xb, x) = stored(&rng.padded(frames as usize, m, p.k, 1.0), st.x);
    let ws = (3.0 / p.k as f32).sqrt();
    let mut w = vec![0f32; k4 * n4];
    for c in 0..p.k as usize {
        for o in 0..p.n as usize {
            w[c * n4 + o] = rng.f() * ws;
        }
    }
    // The kernel's weight buffer; packed kernels hold f16-rounded weights, and the reference
    // multiplies by what the kernel reads.
    let wbuf = p.weight_buffer(w.clone());
    if p.packed {
        w.iter_mut().for_each(|v| *v = half::f16::from_f32(*v).to_f32());
    }
    let mut b = vec![0f32; n4];
    b[..p.n as usize].iter_mut().for_each(|v| *v = rng.f() * 0.1);
    // SE scales are sigmoid outputs: in (0, 1); zero in the padded channels.
    let s: Vec<f32> = if p.scale {
        (0..slots as usize * k4).map(|i| if i % k4 < p.k as usize { 0.5 + 0.5 * rng.f() } else { 0.0 }).collect()
    } else {
        vec![0f32; 4]
    };
    let (rb, r) = stored(&if p.residual { rng.padded(frames as usize, m, p.n, 1.0) } else { vec![0f32; 4] }, st.x);
    let fl = frame_list(&mut rng, frames, slots);
    let out = launch(
        &Kernel::Pointwise(p.clone()),
        st,
        &[&xb, bytes(&wbuf), bytes(&b), bytes(&s), &rb, bytemuck::cast_slice(&fl)],
        slots as usize * m * n4 * st.y.bytes(),
        slots,
    )
    .expect("pointwise runs");
    let mut e = Expect::zeros(slots as usize * m * n4);
    for k in 0..slots as usize {
        let f = fl[k] as usize;
        for mm in 0..m {
            // Padded output channels hold act(0): their weights and bias are zero.
            for o in 0..n4 {
                let (mut acc, mut abs) = (b[o] as f64, (b[o] as f64).abs());
                for c in 0..p.k as usize {
                    let mut xv = x[(f * m + mm) * k4 + c] as f64;
                    if p.scale {
                        xv *= s[k * k4 + c] as f64;
                    }
                    let t = xv * w[c * n4 + o] as f64;
                    acc += t;
                    abs += t.abs();
                }
                let i = (k * m + mm) * n4 + o;
                e.set(i, acc, abs, p.act);
                if p.residual {
                    let rv = r[(f * m + mm) * n4 + o] as f64;
                    e.v[i] += rv;
                    e.tol[i] += 1e-7 * rv.abs();
                }
            }
        }
    }
    e.stored_as(st.y).check(&format!("{p:?} {st:?}"), &load(&out, slots as usize * m * n4, st.y));
}

fn check_depthwise(p: &Depthwise, st: Storage, frames: u32, slots: u32, seed: u64) {
    let mut rng = Rng::new(seed);
    let cp = pad4(p.c) as usize;
    let (h, w, ho, wo, ks) = (p.h as usize, p.w as usize, p.ho as usize, p.wo as usize, p.ks as usize);
    let (xb, x) = stored(&rng.padded(frames as usize, h * w, p.c, 1.0), st.x);
    let wt = rng.padded(ks * ks, 1, p.c, 1.0 / ks as f32);
    let b = rng.padded(1, 1, p.c, 0.1);
    let fl = frame_list(&mut rng, frames, slots);
    let out = launch(
        &Kernel::Depthwise(p.clone()),
        st,
        &[&xb, bytes(&wt), bytes(&b), bytemuck::cast_slice(&fl)],
        slots as usize * ho * wo * cp * st.y.bytes(),
        slots,
    )
    .expect("depthwise runs");
    let mut e = Expect::zeros(slots as usize * ho * wo * cp);
    for (k, &f) in fl.iter().enumerate() {
        let frame = f as usize * h * w * cp;
        depthwise_ref(p, &wt, &b, k, |j| (x[frame + j] as f64, 0.0), &mut e);
    }
    e.stored_as(st.y).check(&format!("{p:?} {st:?}"), &load(&out, slots as usize * ho * wo * cp, st.y));
}

/// Input coordinate of output `o`'s tap `k` along one axis of `n` (stride, leading padding),
/// or `None` where the tap falls in the zero padding. Shared by the conv and depthwise references.
fn tap_at(o: usize, k: usize, stride: u32, pad: u32, n: usize) -> Option<usize> {
    (o * stride as usize + k).checked_sub(pad as usize).filter(|&i| i < n)
}

/// The f64 depthwise reference of frame slot `k` into `e`, over the real channels (padded
/// ones stay 0). `input(j)` is the input map's value and tolerance at
/// `j = (iy * w + ix) * cp + c`: tolerance 0 for a stored map, an upstream layer's for a
/// computed one, carried through each tap's |weight| (and 1.2x through the activation).
fn depthwise_ref(p: &Depthwise, wt: &[f32], b: &[f32], k: usize, input: impl Fn(usize) -> (f64, f64), e: &mut Expect) {
    let cp = pad4(p.c) as usize;
    let (h, w, ho, wo, ks) = (p.h as usize, p.w as usize, p.ho as usize, p.wo as usize, p.ks as usize);
    for oy in 0..ho {
        for ox in 0..wo {
            for c in 0..p.c as usize {
                let (mut acc, mut abs, mut carried) = (b[c] as f64, (b[c] as f64).abs(), 0.0);
                for ky in 0..ks {
                    for kx in 0..ks {
                        let (Some(iy), Some(ix)) =
                            (tap_at(oy, ky, p.stride, p.pad_t, h), tap_at(ox, kx, p.stride, p.pad_l, w))
                        else {
                            continue;
                        };
                        let (v, tol) = input((iy * w + ix) * cp + c);
                        let tap = wt[(ky * ks + kx) * cp + c] as f64;
                        acc += v * tap;
                        abs += (v * tap).abs();
                        carried += tol * tap.abs();
                    }
                }
                let i = ((k * ho + oy) * wo + ox) * cp + c;
                e.set(i, acc, abs, p.act);
                e.tol[i] += 1.2 * carried;
            }
        }
    }
}

/// The fused expand + depthwise kernel against the two layers in f64: the expanded map with
/// its own tolerance (as for a 1x1 output), then the depthwise conv over it, whose tolerance adds
/// each tap's |weight| times its input's.
fn check_expand_dw(p: &ExpandDepthwise, st: Storage, frames: u32, slots: u32, seed: u64) {
    let mut rng = Rng::new(seed);
    let (kp, cp) = (pad4(p.k) as usize, pad4(p.c) as usize);
    let (h, w, ho, wo) = (p.h as usize, p.w as usize, p.ho as usize, p.wo as usize);
    let ks = p.ks() as usize;
    // The depthwise half, for its reference.
    let dw = Depthwise {
        h: p.h,
        w: p.w,
        c: p.c,
        ho: p.ho,
        wo: p.wo,
        ks: p.ks(),
        stride: p.stride(),
        pad_t: p.pad_t,
        pad_l: p.pad_l,
        act: p.act,
        variant: Variant::Tiled,
        packed: false,
    };
    let (xb, x) = stored(&rng.padded(frames as usize, h * w, p.k, 1.0), st.x);
    let ws = (3.0 / p.k as f32).sqrt();
    let mut we = vec![0f32; kp * cp];
    for i in 0..p.k as usize {
        for o in 0..p.c as usize {
            we[i * cp + o] = rng.f() * ws;
        }
    }
    let be = rng.padded(1, 1, p.c, 0.1);
    let wd = rng.padded(ks * ks, 1, p.c, 1.0 / ks as f32);
    let bd = rng.padded(1, 1, p.c, 0.1);
    let fl = frame_list(&mut rng, frames, slots);
    let out = launch(
        &Kernel::ExpandDepthwise(p.clone()),
        st,
        &[&xb, bytes(&we), bytes(&be), bytes(&wd), bytes(&bd), bytemuck::cast_slice(&fl)],
        slots as usize * ho * wo * cp * st.y.bytes(),
        slots,
    )
    .expect("expand_dw runs");
    let mut e = Expect::zeros(slots as usize * ho * wo * cp);
    for (k, &f) in fl.iter().enumerate() {
        let f = f as usize;
        // The expanded map of frame f and each value's tolerance.
        let mut ex = Expect::zeros(h * w * cp);
        for px in 0..h * w {
            for o in 0..cp {
                let (mut acc, mut abs) = (be[o] as f64, (be[o] as f64).abs());
                for i in 0..p.k as usize {
                    let t = x[(f * h * w + px) * kp + i] as f64 * we[i * cp + o] as f64;
                    acc += t;
                    abs += t.abs();
                }
                ex.set(px * cp + o, acc, abs, p.act);
            }
        }
        depthwise_ref(&dw, &wd, &bd, k, |j| (ex.v[j], ex.tol[j]), &mut e);
    }
    e.stored_as(st.y).check(&format!("{p:?} {st:?}"), &load(&out, slots as usize * ho * wo * cp, st.y));
}

fn check_conv(p: &Conv2d, st: Storage, frames: u32, slots: u32, seed: u64) {
    let mut rng = Rng::new(seed);
    let (cip, cop) = (pad4(p.ci) as usize, pad4(p.co) as usize);
    let (h, w, ho, wo, kh, kw) =
        (p.h as usize, p.w as usize, p.ho as usize, p.wo as usize, p.kh as usize, p.kw as usize);
    let (xb, x) = stored(&rng.padded(frames as usize, h * w, p.ci, 1.0), st.x);
    let ws = (3.0 / (p.ci as f32 * (kh * kw) as f32)).sqrt();
    let mut wt = vec![0f32; kh * kw * cip * cop];
    for t in 0..kh * kw {
        for ci in 0..p.ci as usize {
            for co in 0..p.co as usize {
                wt[(t * cip + ci) * cop + co] = rng.f() * ws;
            }
        }
    }
    let b = rng.padded(1, 1, p.co, 0.1);
    let fl = frame_list(&mut rng, frames, slots);
    let out_len = slots as usize * p.out_frame as usize;
    // f16 outputs: round the byte length up to whole 4-byte words (bindings are word-sized).
    let out = launch(
        &Kernel::Conv2d(p.clone()),
        st,
        &[&xb, bytes(&wt), bytes(&b), bytemuck::cast_slice(&fl)],
        (out_len * st.y.bytes()).div_ceil(4) * 4,
        slots,
    )
    .expect("conv2d runs");
    let mut e = Expect::zeros(out_len);
    for (k, &f) in fl.iter().enumerate().take(slots as usize) {
        let f = f as usize;
        for oy in 0..ho {
            for ox in 0..wo {
                for co in 0..p.co as usize {
                    let (mut acc, mut abs) = (b[co] as f64, (b[co] as f64).abs());
                    for ky in 0..kh {
                        for kx in 0..kw {
                            let (Some(iy), Some(ix)) =
                                (tap_at(oy, ky, p.stride, p.pad_t, h), tap_at(ox, kx, p.stride, p.pad_l, w))
                            else {
                                continue;
                            };
                            for ci in 0..p.ci as usize {
                                let t = x[((f * h + iy) * w + ix) * cip + ci] as f64
                                    * wt[((ky * kw + kx) * cip + ci) * cop + co] as f64;
                                acc += t;
                                abs += t.abs();
                            }
                        }
                    }
                    let pix = oy * wo + ox;
                    let (split, at) = (p.split as usize, k * p.out_frame as usize);
                    let i = if co < split {
                        at + p.out_offset as usize + pix * p.out_pix as usize + co
                    } else {
                        at + p.out2_offset as usize + pix * p.out2_pix as usize + co - split
                    };
                    e.set(i, acc, abs, p.act);
                }
            }
        }
    }
    e.stored_as(st.y).check(&format!("{p:?} {st:?}"), &load(&out, out_len, st.y));
}

fn check_pool(p: &PoolMean, st: Storage, frames: u32, slots: u32, seed: u64) {
    let mut rng = Rng::new(seed);
    let cp = pad4(p.c) as usize;
    let hw = p.hw as usize;
    let (xb, x) = stored(&rng.padded(frames as usize, hw, p.c, 1.0), st.x);
    let fl = frame_list(&mut rng, frames, slots);
    let (parts, len) = (p.parts as usize, slots as usize * p.parts as usize * cp);
    let out = launch(&Kernel::PoolMean(p.clone()), st, &[&xb, bytemuck::cast_slice(&fl)], len * st.y.bytes(), slots)
        .expect("pool runs");
    // Part j sums pixels [j * chunk, (j + 1) * chunk) and divides by all the pixels.
    let chunk = hw.div_ceil(parts);
    let mut e = Expect::zeros(len);
    for k in 0..slots as usize {
        for j in 0..parts {
            for c in 0..p.c as usize {
                let px = (j * chunk).min(hw)..((j + 1) * chunk).min(hw);
                let vals: Vec<f64> = px.map(|q| x[(fl[k] as usize * hw + q) * cp + c] as f64).collect();
                let abs: f64 = vals.iter().map(|v| v.abs()).sum::<f64>() / hw as f64;
                e.set((k * parts + j) * cp + c, vals.iter().sum::<f64>() / hw as f64, abs, Act::None);
            }
        }
    }
    e.stored_as(st.y).check(&format!("{p:?} {st:?}"), &load(&out, len, st.y));
}

fn check_linear(p: &Linear, slots: u32, seed: u64) {
    let mut rng = Rng::new(seed);
    let (ip, op, parts) = (pad4(p.i) as usize, pad4(p.o) as usize, p.parts as usize);
    let x = rng.padded(slots as usize * parts, 1, p.i, 1.0);
    let w = rng.padded(p.o as usize, 1, p.i, (3.0 / p.i as f32).sqrt());
    let b: Vec<f32> = (0..p.o).map(|_| rng.f() * 0.1).collect();
    let out = launch(
        &Kernel::Linear(p.clone()),
        Storage::F32,
        &[bytes(&x), bytes(&w), bytes(&b)],
        slots as usize * op * 4,
        slots,
    )
    .expect("linear runs");
    let mut e = Expect::zeros(slots as usize * op);
    for k in 0..slots as usize {
        for o in 0..p.o as usize {
            let (mut acc, mut abs) = (b[o] as f64, (b[o] as f64).abs());
            for (j, i) in (0..parts).flat_map(|j| (0..p.i as usize).map(move |i| (j, i))) {
                let t = x[(k * parts + j) * ip + i] as f64 * w[o * ip + i] as f64;
                acc += t;
                abs += t.abs();
            }
            e.set(k * op + o, acc, abs, p.act);
        }
    }
    e.check(&format!("{p:?}"), &to_f32(&out));
}

fn check_preprocess(p: &Preprocess, st: Storage, slots: u32, seed: u64) {
    let mut rng = Rng::new(seed);
    let (oh, ow) = (p.oh as usize, p.ow as usize);
    let px: Vec<u32> = (0..slots as usize * 4 * oh * ow).map(|_| (rng.0.next() & 0xFF_FFFF) as u32).collect();
    let lam: Vec<f32> = (0..slots as usize * (oh + ow)).map(|_| 0.5 + 0.5 * rng.f()).collect();
    let out = launch(
        &Kernel::Preprocess(p.clone()),
        st,
        &[bytemuck::cast_slice(&px), bytes(&lam)],
        slots as usize * oh * ow * 4 * st.y.bytes(),
        slots,
    )
    .expect("preprocess runs");
    let mut e = Expect::zeros(slots as usize * oh * ow * 4);
    for k in 0..slots as usize {
        for y in 0..oh {
            for x in 0..ow {
                let h1 = lam[k * (oh + ow) + y] as f64;
                let w1 = lam[k * (oh + ow) + oh + x] as f64;
                for c in 0..3 {
                    let v = |r: usize, col: usize| {
                        // px[k][y][x][2a + b] = source pixel (row a, column b) of output (y, x).
                        let (a, b) = (r - 2 * y, col - 2 * x);
                        let u = px[((k * oh + y) * ow + x) * 4 + 2 * a + b];
                        ((u >> (8 * c)) & 255) as f64 / 255.0
                    };
                    let n = |v: f64| (v - p.mean[c] as f64) / p.std[c] as f64;
                    let r = (1.0 - h1) * ((1.0 - w1) * n(v(2 * y, 2 * x)) + w1 * n(v(2 * y, 2 * x + 1)))
                        + h1 * ((1.0 - w1) * n(v(2 * y + 1, 2 * x)) + w1 * n(v(2 * y + 1, 2 * x + 1)));
                    e.set(((k * oh + y) * ow + x) * 4 + c, r, 3.0, Act::None);
                }
            }
        }
    }
    e.stored_as(st.y).check(&format!("{p:?} {st:?}"), &load(&out, slots as usize * oh * ow * 4, st.y));
}

const ACTS: [Act; 5] = [Act::None, Act::Relu, Act::Relu6, Act::Silu, Act::Sigmoid];

/// `GATED_SSD_LONG_TESTS=1` (anything but empty or `0`): the long sweeps.
fn long_tests() -> bool {
    std::env::var_os("GATED_SSD_LONG_TESTS").is_some_and(|v| !v.is_empty() && v != "0")
}

/// Shapes per variant in the default sweeps: variant `v` takes the shapes `i` with
/// `(i + v) % SHARE == 0`, so neighbouring variants (rows 2, 4, 8 of one column block, say)
/// see different shapes and every shape is checked by some variant.
const SHARE: u64 = 3;

/// The number of shapes of a sweep whose every shape is one launch of a costly kernel:
/// `short` by default (the shapes that pin the edges come first), `long` in the long sweeps.
fn sweep(short: u64, long: u64) -> u64 {
    if long_tests() {
        long
    } else {
        short
    }
}

/// Whether shape `i` of a sweep is checked with the variant at index `v` of its list.
fn takes(i: u64, v: usize) -> bool {
    long_tests() || (i + v as u64).is_multiple_of(SHARE)
}

/// The SE scale and residual of shape `i` of a default sweep: each variant's shapes
/// (`i`, `i + SHARE`, ...) go through all four combinations of the two flags.
fn flags_of(i: u64) -> (bool, bool) {
    let j = i / SHARE;
    (j % 2 == 1, (j / 2) % 2 == 1)
}

/// Subgroup-broadcast kernels (1x1 and dense), run only where the adapter's subgroups are
/// exactly 8 wide: blocks of 2|4|8 rows x 1|2|4|8 columns (the packed 1x1 kernel's) are
/// covered by one with the same code paths; the wider blocks of the plan are in `SG_WIDE`.
const SUBGROUP_VARIANTS: [Variant; 6] = [
    Variant::SubgroupBlocked { rm: 2, cn: 4 },
    Variant::SubgroupBlocked { rm: 4, cn: 1 },
    Variant::SubgroupBlocked { rm: 4, cn: 4 },
    Variant::SubgroupBlocked { rm: 8, cn: 2 },
    Variant::SubgroupBlocked { rm: 8, cn: 4 },
    Variant::SubgroupBlocked { rm: 8, cn: 8 },
];

fn subgroups_of_8() -> bool {
    let r = ctx().report().clone();
    r.subgroups && r.subgroup_sizes == (8, 8)
}

/// The pool's reductions: through workgroup memory, and by subgroup operations where the
/// adapter has them.
fn pool_variants() -> Vec<bool> {
    if ctx().report().subgroups {
        vec![false, true]
    } else {
        vec![false]
    }
}

/// The real pools (gate: 10x10 x 1280; B0's squeeze-excitation: 150x150 x 32 down to 10x10 x
/// 1152) and the edges of the subgroup reduction's 64-thread stride, in both reductions.
#[test]
fn pool_shapes() {
    let _cost = Cost::start();
    let mut shapes = vec![(100, 1280), (22500, 32), (5625, 144), (1444, 240), (361, 672), (100, 1152)];
    shapes.extend([(1, 1), (1, 5), (63, 8), (64, 4), (65, 12), (127, 3), (128, 64), (129, 257)]);
    for (i, &(hw, c)) in shapes.iter().enumerate() {
        for subgroups in pool_variants() {
            // One pixel range (the CPU families) and the tiled family's ranges.
            let mut parts = vec![1, pool_parts(hw)];
            parts.dedup();
            for parts in parts {
                check_pool(&PoolMean { hw, c, subgroups, parts }, Storage::F32, 3, 2, 1500 + i as u64);
            }
        }
    }
}

/// Every GEMM-like kernel variant: the tiled one and register blocks covering rows 2, 4 and 8
/// and columns 1, 2, 4 and 8.
const GEMM_VARIANTS: [Variant; 7] = [
    Variant::Tiled,
    Variant::RegisterBlocked { rm: 2, cn: 2 },
    Variant::RegisterBlocked { rm: 4, cn: 1 },
    Variant::RegisterBlocked { rm: 4, cn: 8 },
    Variant::RegisterBlocked { rm: 8, cn: 1 },
    Variant::RegisterBlocked { rm: 8, cn: 2 },
    Variant::RegisterBlocked { rm: 8, cn: 4 },
];

/// The 1x1 and dense variants this adapter can run: every GEMM variant, plus the subgroup ones
/// where subgroups are exactly 8 wide.
fn gemm_variants() -> Vec<Variant> {
    let sg: &[Variant] = if subgroups_of_8() { &SUBGROUP_VARIANTS } else { &[] };
    GEMM_VARIANTS.iter().chain(sg).copied().collect()
}

/// The depthwise variants this adapter can run (the subgroup ones where subgroups are 8 wide).
fn depthwise_variants() -> Vec<Variant> {
    let mut v =
        vec![Variant::Tiled, Variant::RegisterBlocked { rm: 4, cn: 1 }, Variant::RegisterBlocked { rm: 8, cn: 1 }];
    if subgroups_of_8() {
        // depthwise_sg: rm pixels along x, cn output rows.
        v.extend([
            Variant::SubgroupBlocked { rm: 4, cn: 1 },
            Variant::SubgroupBlocked { rm: 8, cn: 1 },
            Variant::SubgroupBlocked { rm: 4, cn: 2 },
            Variant::SubgroupBlocked { rm: 8, cn: 2 },
            Variant::SubgroupBlocked { rm: 4, cn: 4 },
            Variant::SubgroupBlocked { rm: 8, cn: 4 },
            // The even splits of `depthwise_variant` on 10- and 19-wide maps, and one between.
            Variant::SubgroupBlocked { rm: 5, cn: 4 },
            Variant::SubgroupBlocked { rm: 7, cn: 4 },
            Variant::SubgroupBlocked { rm: 6, cn: 2 },
        ]);
    }
    v
}

fn random_pointwise(rng: &mut Rng) -> Pointwise {
    Pointwise {
        m: 1 + rng.below(300),
        k: 1 + rng.below(70),
        n: 1 + rng.below(90),
        act: ACTS[rng.below(5) as usize],
        scale: rng.below(2) == 1,
        residual: rng.below(2) == 1,
        variant: Variant::Tiled,
        packed: false,
    }
}

fn random_depthwise(rng: &mut Rng) -> Depthwise {
    let (ks, stride) = ([3, 5][rng.below(2) as usize], 1 + rng.below(2));
    random_depthwise_with(rng, ks, stride)
}

/// A random depthwise layer of kernel size `ks` and `stride`.
fn random_depthwise_with(rng: &mut Rng, ks: u32, stride: u32) -> Depthwise {
    let (h, w, c) = (1 + rng.below(23), 1 + rng.below(23), 1 + rng.below(30));
    let pad = rng.below(ks);
    let ho = (h + 2 * pad).saturating_sub(ks) / stride + 1;
    let wo = (w + 2 * pad).saturating_sub(ks) / stride + 1;
    let act = ACTS[rng.below(4) as usize];
    Depthwise { h, w, c, ho, wo, ks, stride, pad_t: pad, pad_l: pad, act, variant: Variant::Tiled, packed: false }
}

fn random_conv(rng: &mut Rng) -> Conv2d {
    let (k, stride) = (1 + 2 * rng.below(2), 1 + rng.below(2));
    let p = random_conv_with(rng, k, stride);
    random_out_layout(rng, p)
}

/// A random dense conv of kernel size `k` and `stride` into a plain map.
fn random_conv_with(rng: &mut Rng, k: u32, stride: u32) -> Conv2d {
    let (h, w, ci, co) = (1 + rng.below(12), 1 + rng.below(12), 1 + rng.below(20), 1 + rng.below(30));
    let pad = rng.below(k);
    let ho = (h + 2 * pad).saturating_sub(k) / stride + 1;
    let wo = (w + 2 * pad).saturating_sub(k) / stride + 1;
    Conv2d {
        h,
        w,
        ci,
        ho,
        wo,
        kh: k,
        kw: k,
        stride,
        pad_t: pad,
        pad_l: pad,
        co,
        act: ACTS[rng.below(4) as usize],
        out_frame: ho * wo * pad4(co),
        out_offset: 0,
        out_pix: pad4(co),
        split: co,
        out2_offset: 0,
        out2_pix: 0,
        variant: Variant::Tiled,
    }
}

/// One of the output layouts a dense conv writes: a plain map (channel stride padded to 4);
/// one head at an offset inside a larger frame slot with exact channel stride; or both heads
/// of a level, channels from `split` on in a second region further into the slot (split
/// anywhere, not only at a multiple of 4).
fn random_out_layout(rng: &mut Rng, p: Conv2d) -> Conv2d {
    let kind = rng.below(3);
    out_layout(rng, p, kind)
}

/// Output layout `kind` (0, 1, 2: as listed at [`random_out_layout`]) with random offsets.
fn out_layout(rng: &mut Rng, p: Conv2d, kind: u32) -> Conv2d {
    let (px, co) = (p.ho * p.wo, p.co);
    match kind {
        0 => Conv2d { out_pix: pad4(co), out_offset: 0, split: co, out_frame: px * pad4(co) + rng.below(9), ..p },
        1 => {
            let out_offset = 3 + rng.below(20);
            Conv2d { out_pix: co, out_offset, split: co, out_frame: out_offset + px * co + rng.below(9), ..p }
        }
        _ => {
            let split = if co > 1 { 1 + rng.below(co - 1) } else { co };
            let out_offset = rng.below(20);
            let out2_offset = out_offset + px * split + rng.below(20);
            let out_frame = out2_offset + px * (co - split) + rng.below(9);
            Conv2d { out_pix: split, out_offset, split, out2_offset, out2_pix: co - split, out_frame, ..p }
        }
    }
}

/// Every 1x1 variant on random shapes (partial row and column blocks, channels not a multiple
/// of 4), each with and without the SE scale and the residual.
#[test]
fn pointwise_random_shapes() {
    let _cost = Cost::start();
    let mut rng = Rng::new(1);
    for i in 0..12u64 {
        let (scale, residual) = flags_of(i);
        let p = Pointwise { scale, residual, ..random_pointwise(&mut rng) };
        let slots = 1 + rng.below(3);
        for (_, variant) in gemm_variants().into_iter().enumerate().filter(|&(v, _)| takes(i, v)) {
            check_pointwise(&Pointwise { variant, ..p.clone() }, Storage::F32, 3, slots, 100 + i);
        }
    }
}

/// Column blocks only the subgroup 1x1 and dense kernels take (up to 16 vec4 columns, any
/// count, odd ones included: the even split of `subgroup_columns` gives e.g. 3, 5, 6, 10, 14
/// or 15), in f32 and with f16 maps in and f32 out (the mixed storage the kernels accept).
const SG_WIDE: [Variant; 11] = [
    Variant::SubgroupBlocked { rm: 8, cn: 16 },
    Variant::SubgroupBlocked { rm: 2, cn: 16 },
    Variant::SubgroupBlocked { rm: 4, cn: 16 },
    Variant::SubgroupBlocked { rm: 8, cn: 15 },
    Variant::SubgroupBlocked { rm: 4, cn: 12 },
    Variant::SubgroupBlocked { rm: 8, cn: 10 },
    Variant::SubgroupBlocked { rm: 8, cn: 9 },
    Variant::SubgroupBlocked { rm: 4, cn: 9 },
    Variant::SubgroupBlocked { rm: 8, cn: 6 },
    Variant::SubgroupBlocked { rm: 8, cn: 5 },
    Variant::SubgroupBlocked { rm: 4, cn: 3 },
];

#[test]
fn pointwise_wide_subgroup_blocks_random_shapes() {
    let _cost = Cost::start();
    if !subgroups_of_8() {
        return;
    }
    let mut rng = Rng::new(12);
    for i in 0..12u64 {
        // Up to 90 output channels (23 vec4 columns): one or two blocks, the last one partial.
        let (scale, residual) = flags_of(i);
        let p = Pointwise { scale, residual, ..random_pointwise(&mut rng) };
        let slots = 1 + rng.below(3);
        for (_, variant) in SG_WIDE.into_iter().enumerate().filter(|&(v, _)| takes(i, v)) {
            check_pointwise(&Pointwise { variant, ..p.clone() }, Storage::F32, 3, slots, 1300 + i);
        }
        if has_f16() {
            let variant = SG_WIDE[i as usize % SG_WIDE.len()];
            check_pointwise(
                &Pointwise { variant, ..p.clone() },
                Storage { x: Dtype::F16, y: Dtype::F32 },
                3,
                1,
                1350 + i,
            );
        }
    }
}

#[test]
fn conv2d_wide_subgroup_blocks_random_shapes() {
    let _cost = Cost::start();
    if !subgroups_of_8() {
        return;
    }
    let mut rng = Rng::new(13);
    for i in 0..9u64 {
        // Up to 90 output channels (23 vec4 columns): one or two blocks, the last one partial,
        // into plain maps and into head-style strided outputs (each variant's shapes in all
        // three layouts).
        let p = Conv2d { co: 1 + rng.below(90), ..random_conv(&mut rng) };
        let p = out_layout(&mut rng, p, ((i / SHARE) % 3) as u32);
        for (_, variant) in SG_WIDE.into_iter().enumerate().filter(|&(v, _)| takes(i, v)) {
            check_conv(&Conv2d { variant, ..p.clone() }, Storage::F32, 3, 2, 1400 + i);
        }
        if has_f16() {
            let variant = SG_WIDE[i as usize % SG_WIDE.len()];
            check_conv(&Conv2d { variant, ..p.clone() }, Storage { x: Dtype::F16, y: Dtype::F32 }, 3, 1, 1450 + i);
        }
    }
}

/// The subgroup GEMM kernels put the rows of all frame slots in one row space: groups of
/// 8 * RM rows span slots (several where a map has fewer rows than a group) and are spread
/// over the grid's places, some of which stay empty. Small maps on 6 and 16 slots, every row
/// block size, with and without the SE scale (which keeps each slot's rows in whole groups, so
/// a lane's rows share one scale: a group spanning slots under it fails this test).
#[test]
fn gemm_row_space_spans_many_slots() {
    let _cost = Cost::start();
    if !subgroups_of_8() {
        return;
    }
    // Default: each (shape, row block) on one of the two slot counts, in turn, so each row
    // block sees both counts, with and without the scale (the long sweep: both counts).
    let slot_counts = |i: u64, r: usize| -> Vec<(usize, u32)> {
        [6u32, 16]
            .into_iter()
            .enumerate()
            .filter(|&(j, _)| long_tests() || (i as usize + r + j).is_multiple_of(2))
            .collect()
    };
    let mut rng = Rng::new(21);
    for i in 0..4u64 {
        let p = Pointwise { m: 1 + rng.below(40), scale: i % 2 == 1, ..random_pointwise(&mut rng) };
        for (r, rm) in [2, 4, 8].into_iter().enumerate() {
            for (j, slots) in slot_counts(i / 2, r) {
                let variant = Variant::SubgroupBlocked { rm, cn: 4 };
                let seed = 2100 + 10 * i + j as u64;
                check_pointwise(&Pointwise { variant, ..p.clone() }, Storage::F32, 5, slots, seed);
            }
        }
    }
    for i in 0..3u64 {
        let p = random_conv(&mut rng);
        for (r, rm) in [2, 8].into_iter().enumerate() {
            for (j, slots) in slot_counts(i, r) {
                let variant = Variant::SubgroupBlocked { rm, cn: 4 };
                check_conv(&Conv2d { variant, ..p.clone() }, Storage::F32, 5, slots, 2200 + 10 * i + j as u64);
            }
        }
    }
}

/// `conv2d_sg_v4` (whole-vec4 stores) on random shapes whose output layout allows it: plain
/// maps and both heads of a level split at a multiple of 4, at offsets that are multiples of 4;
/// the layouts one float off take the scalar `conv2d_sg`.
#[test]
fn conv2d_vec4_store_random_shapes() {
    let _cost = Cost::start();
    if !subgroups_of_8() {
        return;
    }
    let mut rng = Rng::new(14);
    for i in 0..6u64 {
        let p = Conv2d { co: 4 * (1 + rng.below(23)), ..random_conv(&mut rng) };
        let (px, co) = (p.ho * p.wo, p.co);
        let p = if i % 2 == 0 || co == 4 {
            Conv2d { out_pix: co, out_offset: 0, split: co, out_frame: px * co + 4 * rng.below(3), ..p }
        } else {
            let split = 4 * (1 + rng.below(co / 4 - 1));
            let out_offset = 4 * rng.below(5);
            let out2_offset = out_offset + px * split + 4 * rng.below(5);
            let out_frame = out2_offset + px * (co - split) + 4 * rng.below(3);
            Conv2d { out_pix: split, out_offset, split, out2_offset, out2_pix: co - split, out_frame, ..p }
        };
        let variants = [SG_WIDE[0], SG_WIDE[2], SG_WIDE[7], Variant::SubgroupBlocked { rm: 8, cn: 8 }];
        for (_, variant) in variants.into_iter().enumerate().filter(|&(v, _)| takes(i, v)) {
            let p = Conv2d { variant, ..p.clone() };
            assert!(p.vec4_store(), "{p:?}");
            assert_eq!(Kernel::Conv2d(p.clone()).shader().name(), "conv2d_sg_v4");
            check_conv(&p, Storage::F32, 3, 2, 1500 + i);
        }
        // Each field of the layout one float off in turn (the frame and the regions grown to
        // fit): the scalar kernel, and still the right floats.
        let px = p.ho * p.wo;
        let two = p.split < p.co;
        let mut off = vec![
            Conv2d {
                out_offset: p.out_offset + 1,
                out2_offset: p.out2_offset + 4,
                out_frame: p.out_frame + 8,
                ..p.clone()
            },
            Conv2d { out_frame: p.out_frame + 1, ..p.clone() },
            Conv2d {
                out_pix: p.out_pix + 1,
                out2_offset: p.out2_offset + px,
                out_frame: p.out_frame + 2 * px,
                ..p.clone()
            },
        ];
        if two {
            off.push(Conv2d { out2_offset: p.out2_offset + 1, out_frame: p.out_frame + 4, ..p.clone() });
            off.push(Conv2d { out2_pix: p.out2_pix + 1, out_frame: p.out_frame + px, ..p.clone() });
        }
        for (j, o) in off.into_iter().enumerate() {
            let o = Conv2d { variant: SG_WIDE[j % SG_WIDE.len()], ..o };
            assert!(!o.vec4_store(), "{o:?}");
            assert_eq!(Kernel::Conv2d(o.clone()).shader().name(), "conv2d_sg", "one float off: scalar stores");
            check_conv(&o, Storage::F32, 3, 2, 1600 + 10 * i + j as u64);
        }
        if has_f16() {
            let p = Conv2d { variant: SG_WIDE[i as usize % SG_WIDE.len()], ..p };
            check_conv(&p, Storage::F16, 3, 1, 1550 + i);
        }
    }
}

/// The subgroup depthwise rule: pixels along x in the fewest blocks of at most 8, split evenly,
/// at least 4 (the shipped maps: 150, 75 and 38 wide take 8, 19 wide 7, 10 wide 5); 4 output rows.
#[test]
fn depthwise_pixel_rule() {
    let _cost = Cost::start();
    let sg = KernelProfile::RegisterBlockedSubgroup;
    for wo in 1..=400u32 {
        let Variant::SubgroupBlocked { rm, cn } = sg.depthwise_variant(wo) else {
            panic!("wo {wo}: not a subgroup variant")
        };
        assert!((4..=8).contains(&rm) && cn == 4, "wo {wo}: {rm} x {cn}");
        assert_eq!(wo.div_ceil(rm), wo.div_ceil(8).max(1), "wo {wo}: {rm} pixels need more blocks than 8 would");
        assert!(
            wo < 4 || wo.div_ceil(rm) * rm - wo < wo.div_ceil(rm),
            "wo {wo}: {rm} pixels leave a whole idle pixel per block"
        );
    }
    let rms: Vec<u32> = [150, 75, 38, 19, 10, 3]
        .iter()
        .map(|&wo| match sg.depthwise_variant(wo) {
            Variant::SubgroupBlocked { rm, .. } => rm,
            v => panic!("{v:?}"),
        })
        .collect();
    assert_eq!(rms, [8, 8, 8, 7, 5, 4]);
}

/// The subgroup column rule (1x1 and dense): the fewest blocks of at most 16 vec4 columns, as even as
/// they can be, so no block computes a column that is not there but for the rounding.
#[test]
fn subgroup_column_rule() {
    let _cost = Cost::start();
    for n4 in 1..=400u32 {
        let cn = gated_ssd::kernels::subgroup_columns(n4);
        let blocks = n4.div_ceil(cn);
        assert!((1..=16).contains(&cn), "n4 {n4}: {cn} columns");
        assert_eq!(blocks, n4.div_ceil(16), "n4 {n4}: {cn} columns need {blocks} blocks");
        assert!(blocks * cn - n4 < blocks, "n4 {n4}: {cn} x {blocks} blocks leave a whole idle column per block");
    }
    // The shipped network's widths: 40, 80, 112, 192 and 1152 channels (1x1); 512 and 256
    // (extras), 36 and 24 (both heads of a level in one launch: 6 or 4 anchors x (4 + 2)).
    let cns: Vec<u32> =
        [10, 20, 28, 48, 288, 128, 64, 9, 6].iter().map(|&n4| gated_ssd::kernels::subgroup_columns(n4)).collect();
    assert_eq!(cns, [10, 10, 14, 16, 16, 16, 16, 9, 6]);
    // Only the subgroup family's 1x1 and dense kernels take them; the other families keep
    // `conv_variant` (so does the packed 1x1 kernel: `Selector::pointwise`, checked in select.rs).
    let sg = KernelProfile::RegisterBlockedSubgroup;
    assert_eq!(sg.pointwise_variant(361, 40), Variant::SubgroupBlocked { rm: 8, cn: 10 });
    assert_eq!(sg.pointwise_variant(25, 512), Variant::SubgroupBlocked { rm: 4, cn: 16 });
    assert_eq!(sg.conv_variant(361, 40), Variant::SubgroupBlocked { rm: 8, cn: 8 });
    // Dense: extra.0.2 (512 channels on 5x5) in 8 blocks of 16, the 36-wide heads of the
    // 10x10 level in one block of 9.
    assert_eq!(sg.dense_variant(25, 512), Variant::SubgroupBlocked { rm: 4, cn: 16 });
    assert_eq!(sg.dense_variant(100, 36), Variant::SubgroupBlocked { rm: 8, cn: 9 });
    // Maps of at most 16 pixels (extra.1.2 on 3x3, extra.2.2 on 1x1, the 1x1 before it on
    // 3x3, the last two heads) take 2 pixels per lane.
    assert_eq!(sg.dense_variant(9, 256), Variant::SubgroupBlocked { rm: 2, cn: 16 });
    assert_eq!(sg.dense_variant(1, 24), Variant::SubgroupBlocked { rm: 2, cn: 6 });
    assert_eq!(sg.pointwise_variant(9, 128), Variant::SubgroupBlocked { rm: 2, cn: 16 });
    assert_eq!(sg.pointwise_variant(17, 128), Variant::SubgroupBlocked { rm: 4, cn: 16 });
    // The plain family loads its weights per thread: it keeps 4 pixels there.
    assert_eq!(KernelProfile::RegisterBlocked.conv_variant(9, 256), Variant::RegisterBlocked { rm: 4, cn: 2 });
    for p in [KernelProfile::Tiled, KernelProfile::RegisterBlocked] {
        assert_eq!(p.pointwise_variant(361, 160), p.conv_variant(361, 160), "{p:?}");
        assert_eq!(p.depthwise_variant(10), p.depthwise_variant(150), "{p:?}");
        assert_eq!(p.dense_variant(100, 24), p.conv_variant(100, 24), "{p:?}");
    }
}

/// Every depthwise variant on random shapes, each in every kernel size and stride (a kernel
/// file of its own for the subgroup variants).
#[test]
fn depthwise_random_shapes() {
    let _cost = Cost::start();
    let mut rng = Rng::new(2);
    for i in 0..12u64 {
        let j = (i / SHARE) as usize;
        let p = random_depthwise_with(&mut rng, [3, 5][j % 2], 1 + (j as u32 / 2) % 2);
        for (_, variant) in depthwise_variants().into_iter().enumerate().filter(|&(v, _)| takes(i, v)) {
            check_depthwise(&Depthwise { variant, ..p.clone() }, Storage::F32, 3, 2, 200 + i);
        }
    }
}

/// The fused expand + depthwise kernels on random shapes: every fused kernel, maps from 1x1
/// to 40x40 (partial and single pixel blocks), channel counts that leave lanes without a
/// channel vec4 and vec4s half filled, input channels below the kernel's (padded with zeros),
/// paddings 0 to 2 and every activation (the long sweep: random ones); f32 maps and, where the
/// adapter has f16, f16 maps.
#[test]
fn expand_depthwise_random_shapes() {
    let _cost = Cost::start();
    if !subgroups_of_8() {
        return;
    }
    let mut rng = Rng::new(13);
    for (fi, file) in ExpandDwFile::ALL.into_iter().enumerate() {
        let (ks, stride, k4) = file.shape();
        for i in 0..sweep(3, 4) {
            let (h, w) = if i == 0 { (1, 1) } else { (1 + rng.below(40), 1 + rng.below(40)) };
            let k = 4 * k4 - rng.below(4);
            let c = if i == 1 { 4 * k4 * 6 } else { 1 + rng.below(60) };
            // Paddings 0, 1, 2 and every activation over the two files (the long sweep: random).
            let (pad, act) = (rng.below(ks), ACTS[rng.below(4) as usize]);
            let (pad, act) = if long_tests() { (pad, act) } else { (i as u32, ACTS[(i as usize + 2 * fi) % 4]) };
            let ho = (h + 2 * pad).saturating_sub(ks) / stride + 1;
            let wo = (w + 2 * pad).saturating_sub(ks) / stride + 1;
            let p = ExpandDepthwise::new(h, w, k, c, (ho, wo), ks, stride, (pad, pad), act).expect("a file for it");
            assert_eq!(p.file, file);
            check_expand_dw(&p, Storage::F32, 3, 2, 1400 + i);
            if i % 2 == 1 && ctx().report().f16 {
                check_expand_dw(&p, Storage::F16, 3, 2, 1450 + i);
            }
        }
    }
    // The rule: a file per (kernel size, stride, input vec4s), the subgroup family, f32 maps.
    assert_eq!(ExpandDwFile::find(16, 3, 2), Some(ExpandDwFile::K3S2I16));
    assert_eq!(ExpandDwFile::find(13, 3, 2), Some(ExpandDwFile::K3S2I16), "13 channels pad to 16");
    assert_eq!(ExpandDwFile::find(24, 5, 2), Some(ExpandDwFile::K5S2I24));
    assert_eq!(ExpandDwFile::find(24, 3, 1), None, "stride 1 measured slower fused");
    assert_eq!(ExpandDwFile::find(40, 5, 2), None);
    assert!(!ExpandDepthwise::enabled(KernelProfile::RegisterBlocked));
    assert!(!ExpandDepthwise::enabled(KernelProfile::Tiled));
}

/// The fused depthwise + projection kernel against the two layers in f64: the depthwise map
/// with its own tolerance (`depthwise_ref`), then the projection over it, whose tolerance adds
/// the depthwise values' tolerances times |weight|, then the residual.
fn check_depthwise_project(p: &DepthwiseProject, st: Storage, frames: u32, slots: u32, seed: u64) {
    let mut rng = Rng::new(seed);
    let (cp, np) = (pad4(p.c) as usize, pad4(p.n) as usize);
    let (h, w) = (p.h as usize, p.w as usize);
    let (ho, wo) = p.out_hw();
    let (ho, wo) = (ho as usize, wo as usize);
    let dw = Depthwise {
        h: p.h,
        w: p.w,
        c: p.c,
        ho: ho as u32,
        wo: wo as u32,
        ks: 3,
        stride: 1,
        pad_t: p.pad,
        pad_l: p.pad,
        act: p.act,
        variant: Variant::Tiled,
        packed: false,
    };
    let (xb, x) = stored(&rng.padded(frames as usize, h * w, p.c, 1.0), st.x);
    let wd = rng.padded(9, 1, p.c, 1.0 / 3.0);
    let bd = rng.padded(1, 1, p.c, 0.1);
    let ws = (3.0 / p.c as f32).sqrt();
    let mut wp = vec![0f32; cp * np];
    for i in 0..p.c as usize {
        for o in 0..p.n as usize {
            wp[i * np + o] = rng.f() * ws;
        }
    }
    let bp = rng.padded(1, 1, p.n, 0.1);
    let (rb, r) =
        stored(&if p.residual { rng.padded(frames as usize, ho * wo, p.n, 1.0) } else { vec![0f32; 4] }, st.x);
    let fl = frame_list(&mut rng, frames, slots);
    let out = launch(
        &Kernel::DepthwiseProject(p.clone()),
        st,
        &[&xb, bytes(&wd), bytes(&bd), bytes(&wp), bytes(&bp), &rb, bytemuck::cast_slice(&fl)],
        slots as usize * ho * wo * np * st.y.bytes(),
        slots,
    )
    .expect("dw_project runs");
    let mut e = Expect::zeros(slots as usize * ho * wo * np);
    for (k, &f) in fl.iter().enumerate() {
        let f = f as usize;
        let mut d = Expect::zeros(ho * wo * cp);
        depthwise_ref(&dw, &wd, &bd, 0, |j| (x[f * h * w * cp + j] as f64, 0.0), &mut d);
        for px in 0..ho * wo {
            for o in 0..np {
                let (mut acc, mut abs, mut carried) = (bp[o] as f64, (bp[o] as f64).abs(), 0.0);
                for c in 0..p.c as usize {
                    let wv = wp[c * np + o] as f64;
                    let t = d.v[px * cp + c] * wv;
                    acc += t;
                    abs += t.abs();
                    carried += d.tol[px * cp + c] * wv.abs();
                }
                let i = (k * ho * wo + px) * np + o;
                e.set(i, acc, abs, Act::None);
                e.tol[i] += 1.2 * carried;
                if p.residual {
                    let rv = r[(f * ho * wo + px) * np + o] as f64;
                    e.v[i] += rv;
                    e.tol[i] += 1e-7 * rv.abs();
                }
            }
        }
    }
    e.stored_as(st.y).check(&format!("{p:?} {st:?}"), &load(&out, slots as usize * ho * wo * np, st.y));
}

/// The fused depthwise + projection kernel on random shapes: maps from 1x1 to 40x40 (partial
/// pixel blocks, lanes past the last block), 1 to 60 depthwise channels (vec4s half filled),
/// 1 to 32 projection channels (one column block of 1 to 8 vec4s), padding 1 and 0, every
/// activation, with and without residual; f32 maps and, where the adapter has f16, f16 maps.
#[test]
fn depthwise_project_random_shapes() {
    let _cost = Cost::start();
    if !subgroups_of_8() {
        return;
    }
    let mut rng = Rng::new(15);
    for i in 0..sweep(6, 10) {
        let (h, w) = if i == 0 { (1, 1) } else { (1 + rng.below(40), 1 + rng.below(40)) };
        let p = DepthwiseProject {
            h,
            w,
            c: 1 + rng.below(60),
            pad: if i == 3 { 0 } else { 1 },
            act: ACTS[rng.below(4) as usize],
            n: if i == 1 { 32 } else { 1 + rng.below(32) },
            residual: rng.below(2) == 1,
        };
        // Every activation; residual on and off, in f32 and in f16 (odd shapes).
        let p = DepthwiseProject { act: ACTS[i as usize % 4], residual: i % 4 < 2, ..p };
        check_depthwise_project(&p, Storage::F32, 3, 2, 1500 + i);
        if i % 2 == 1 && ctx().report().f16 {
            check_depthwise_project(&p, Storage::F16, 3, 2, 1550 + i);
        }
    }
}

/// Every dense variant on random shapes, each in both kernel sizes, both strides and all three
/// output layouts.
#[test]
fn conv2d_random_shapes() {
    let _cost = Cost::start();
    let mut rng = Rng::new(3);
    for i in 0..12u64 {
        let j = i / SHARE;
        let p = random_conv_with(&mut rng, 1 + 2 * (j % 2) as u32, 1 + (j / 2 % 2) as u32);
        let p = out_layout(&mut rng, p, (j % 3) as u32);
        for (_, variant) in gemm_variants().into_iter().enumerate().filter(|&(v, _)| takes(i, v)) {
            check_conv(&Conv2d { variant, ..p.clone() }, Storage::F32, 3, 2, 300 + i);
        }
    }
}

#[test]
fn pool_and_linear_random_shapes() {
    let _cost = Cost::start();
    let mut rng = Rng::new(4);
    for i in 0..8u64 {
        let (hw, c) = (1 + rng.below(900), 1 + rng.below(300));
        // Ranges past the map (parts > hw) are zero.
        let parts = 1 + rng.below(5);
        for subgroups in pool_variants() {
            check_pool(&PoolMean { hw, c, subgroups, parts }, Storage::F32, 3, 2, 400 + i);
        }
        let (i_, o, act) = (1 + rng.below(300), 1 + rng.below(40), ACTS[rng.below(5) as usize]);
        check_linear(&Linear { i: i_, o, act, parts: 1 + rng.below(3) }, 3, 500 + i);
    }
}

#[test]
fn preprocess_random_weights() {
    let _cost = Cost::start();
    check_preprocess(
        &Preprocess { oh: 300, ow: 300, mean: [0.485, 0.456, 0.406], std: [0.229, 0.224, 0.225] },
        Storage::F32,
        2,
        600,
    );
    check_preprocess(&Preprocess { oh: 17, ow: 9, mean: [0.5, 0.25, 0.0], std: [0.5, 1.0, 2.0] }, Storage::F32, 3, 601);
}

/// The launches (kernel and storage) already checked by `every_real_layer` in this run: the
/// configs share most of their layers (B0's backbone is the three-class config's), and a
/// launch with the same constants and storage is the same pipeline on the same shape.
fn first_check(key: &str) -> bool {
    static SEEN: std::sync::Mutex<Option<std::collections::HashSet<String>>> = std::sync::Mutex::new(None);
    let mut seen = SEEN.lock().unwrap_or_else(|e| e.into_inner());
    long_tests() || seen.get_or_insert_with(Default::default).insert(key.to_string())
}

/// Every kernel launch of the real model with one kernel family, one slot each, random data,
/// with feature maps stored as `maps` (each launch with the storage the plan gives it). One
/// test per (config, storage, family), so the two test threads share the work evenly.
fn every_real_layer(config: &str, maps: Dtype, profile: KernelProfile) {
    if profile == KernelProfile::RegisterBlockedSubgroup && !subgroups_of_8() {
        eprintln!("adapter subgroups are not 8 wide: the subgroup family is not selectable here, nothing to test");
        return;
    }
    if maps == Dtype::F16 && !has_f16() {
        return;
    }
    let bytes = common::synth_weights(config);
    let wf = gated_ssd::weights::WeightFile::from_bytes(bytes, config).expect("synth weights parse");
    let ops = gated_ssd::model::build_stored(&wf, profile, maps).expect("graph builds").ops;
    if profile == KernelProfile::RegisterBlockedSubgroup {
        check_subgroup_plan(config, maps, &ops);
    }
    let mut seen = std::collections::HashSet::new();
    let mut checked = 0;
    for (i, op) in ops.iter().enumerate() {
        let key = format!("{:?} {:?}", op.kernel, op.storage);
        if !seen.insert(key.clone()) || !first_check(&key) {
            continue;
        }
        checked += 1;
        let seed = 1000 + i as u64;
        match &op.kernel {
            Kernel::Pointwise(p) => check_pointwise(p, op.storage, 2, 1, seed),
            Kernel::Depthwise(p) => check_depthwise(p, op.storage, 2, 1, seed),
            Kernel::ExpandDepthwise(p) => check_expand_dw(p, op.storage, 2, 1, seed),
            Kernel::DepthwiseProject(p) => check_depthwise_project(p, op.storage, 2, 1, seed),
            Kernel::Conv2d(p) => check_conv(p, op.storage, 2, 1, seed),
            Kernel::PoolMean(p) => check_pool(p, op.storage, 2, 1, seed),
            Kernel::Linear(p) => {
                assert_eq!(op.storage, Storage::F32, "{}: linear layers read and write f32", op.name);
                check_linear(p, 1, seed)
            }
            Kernel::Preprocess(p) => check_preprocess(p, op.storage, 1, seed),
            Kernel::GateCompact(_) => unreachable!("the plan adds gate compaction, the model has none"),
        }
    }
    eprintln!(
        "{config} ({maps:?} maps, {profile:?}): {} distinct launches, {checked} checked here, the rest by another config",
        seen.len()
    );
}

/// The subgroup family's plan takes the packed, fused and vec4-store kernels where it should,
/// so that [`every_real_layer`] checks each of them on every such layer shape.
fn check_subgroup_plan(config: &str, maps: Dtype, ops: &[gated_ssd::model::Op]) {
    let count = |f: &dyn Fn(&Kernel) -> bool| ops.iter().filter(|op| f(&op.kernel)).count();
    let packed = count(&|k| matches!(k, Kernel::Pointwise(p) if p.packed));
    let packed_dw = count(&|k| matches!(k, Kernel::Depthwise(p) if p.packed));
    // With f16 maps the plan runs the wide 1x1 and depthwise layers packed.
    if maps == Dtype::F16 {
        assert!(packed >= 20, "{config}: only {packed} packed 1x1 launches in the f16 plan");
        assert!(packed_dw >= 14, "{config}: only {packed_dw} packed depthwise launches in the f16 plan");
    }
    // features.2.0 and .3.0 fuse expand + depthwise, f32 or f16 maps; and, without SE (Lite0)
    // and with f32 maps, the depthwise + projection of features.1.0 and .2.1 (3x3 stride 1,
    // projections of 16 and 24 channels).
    let fused = count(&|k| matches!(k, Kernel::ExpandDepthwise(_)));
    assert_eq!(fused, 2, "{config}: fused expand + depthwise launches in the subgroup plan");
    let dwp = count(&|k| matches!(k, Kernel::DepthwiseProject(_)));
    let want = if config.contains("lite0") && maps == Dtype::F32 { 2 } else { 0 };
    assert_eq!(dwp, want, "{config} ({maps:?}): fused depthwise + projection launches in the subgroup plan");
    // With two classes (person and background) every dense layer (stem, extras, fused heads)
    // stores whole vec4s; with three classes the heads of the 6-anchor levels have 3 x 6 class
    // values per pixel and take the scalar stores (and so are checked too), the 4-anchor ones
    // (12 values) the vec4 stores.
    let named = |shader: &str| -> Vec<&str> {
        ops.iter().filter(|op| op.kernel.shader().name() == shader).map(|op| op.name.as_str()).collect()
    };
    let (scalar, vec4) = (named("conv2d_sg"), named("conv2d_sg_v4"));
    if config.contains("_c3") {
        assert!(!scalar.is_empty(), "{config}: the 6-anchor three-class heads should take the scalar stores");
    } else {
        assert!(scalar.is_empty(), "{config}: dense layers with scalar stores in the subgroup plan: {scalar:?}");
    }
    assert!(vec4.len() >= 4, "{config}: only {vec4:?} dense layers store vec4s in the subgroup plan");
    eprintln!(
        "{config} ({maps:?} maps): {packed} packed 1x1, {packed_dw} packed depthwise, {fused} fused expand + depthwise"
    );
}

/// One test per (config, storage, kernel family) of [`every_real_layer`].
macro_rules! every_real_layer_tests {
    ($($name:ident: $config:literal, $maps:ident, $profile:ident;)*) => {$(
        #[test]
        fn $name() {
            let _cost = Cost::start();
            every_real_layer($config, Dtype::$maps, KernelProfile::$profile);
        }
    )*};
}

every_real_layer_tests! {
    every_real_layer_b0_tiled: "efficientnet_b0", F32, Tiled;
    every_real_layer_b0_blocked: "efficientnet_b0", F32, RegisterBlocked;
    every_real_layer_b0_subgroup: "efficientnet_b0", F32, RegisterBlockedSubgroup;
    every_real_layer_lite0_tiled: "efficientnet_lite0", F32, Tiled;
    every_real_layer_lite0_blocked: "efficientnet_lite0", F32, RegisterBlocked;
    every_real_layer_lite0_subgroup: "efficientnet_lite0", F32, RegisterBlockedSubgroup;
    every_real_layer_three_classes_tiled: "efficientnet_b0_c3w64", F32, Tiled;
    every_real_layer_three_classes_blocked: "efficientnet_b0_c3w64", F32, RegisterBlocked;
    every_real_layer_three_classes_subgroup: "efficientnet_b0_c3w64", F32, RegisterBlockedSubgroup;
    every_real_layer_b0_f16_storage_tiled: "efficientnet_b0", F16, Tiled;
    every_real_layer_b0_f16_storage_blocked: "efficientnet_b0", F16, RegisterBlocked;
    every_real_layer_b0_f16_storage_subgroup: "efficientnet_b0", F16, RegisterBlockedSubgroup;
    every_real_layer_lite0_f16_storage_tiled: "efficientnet_lite0", F16, Tiled;
    every_real_layer_lite0_f16_storage_blocked: "efficientnet_lite0", F16, RegisterBlocked;
    every_real_layer_lite0_f16_storage_subgroup: "efficientnet_lite0", F16, RegisterBlockedSubgroup;
}

fn has_f16() -> bool {
    let yes = ctx().report().f16;
    if !yes {
        eprintln!("adapter has no shader-f16: f16 storage is not selectable here, nothing to test");
    }
    yes
}

/// The f16-storage variant of every kernel family on random shapes: f16 in and out, and f16 in
/// with f32 out (the heads and pooling).
#[test]
fn f16_storage_random_shapes() {
    let _cost = Cost::start();
    if !has_f16() {
        return;
    }
    let mut rng = Rng::new(9);
    let io = [Storage::F16, Storage { x: Dtype::F16, y: Dtype::F32 }];
    // Each variant's shapes (every third) alternate between the two storages.
    for i in 0..6u64 {
        let st = io[i as usize % 2];
        let p = random_pointwise(&mut rng);
        for (_, variant) in gemm_variants().into_iter().enumerate().filter(|&(v, _)| takes(i, v)) {
            check_pointwise(&Pointwise { variant, ..p.clone() }, st, 3, 2, 700 + i);
        }
        let d = random_depthwise(&mut rng);
        for (_, variant) in depthwise_variants().into_iter().enumerate().filter(|&(v, _)| takes(i, v)) {
            check_depthwise(&Depthwise { variant, ..d.clone() }, st, 3, 2, 800 + i);
        }
        let c = random_conv(&mut rng);
        for (_, variant) in gemm_variants().into_iter().enumerate().filter(|&(v, _)| takes(i, v)) {
            check_conv(&Conv2d { variant, ..c.clone() }, st, 3, 2, 900 + i);
        }
        let (hw, c) = (1 + rng.below(900), 1 + rng.below(300));
        for subgroups in pool_variants() {
            check_pool(&PoolMean { hw, c, subgroups, parts: pool_parts(hw) }, io[1], 3, 2, 1000 + i);
        }
    }
    check_preprocess(
        &Preprocess { oh: 17, ow: 9, mean: [0.5, 0.25, 0.0], std: [0.5, 1.0, 2.0] },
        Storage { x: Dtype::F32, y: Dtype::F16 },
        3,
        1100,
    );
}

/// The packed-f16 1x1 kernel (8 channels per word) on random shapes with channels in
/// multiples of 8, every block it can run with, scale and residual on and off; and the rule
/// that picks it.
#[test]
fn f16_packed_pointwise_random_shapes() {
    let _cost = Cost::start();
    if !has_f16() || !subgroups_of_8() {
        return;
    }
    let mut rng = Rng::new(11);
    for i in 0..12u64 {
        let (scale, residual) = flags_of(i);
        let p = Pointwise {
            k: 8 * (1 + rng.below(12)),
            n: 8 * (1 + rng.below(12)),
            scale,
            residual,
            ..random_pointwise(&mut rng)
        };
        let blocks = [(4, 2), (8, 4), (8, 8), (4, 8), (2, 4)];
        for (_, (rm, cn)) in blocks.into_iter().enumerate().filter(|&(v, _)| takes(i, v)) {
            let q = Pointwise { variant: Variant::SubgroupBlocked { rm, cn }, packed: true, ..p.clone() };
            assert!(q.packable(Storage::F16), "{q:?} is packable");
            check_pointwise(&q, Storage::F16, 3, 2, 1200 + i);
        }
    }
    let base =
        Pointwise { k: 16, n: 24, variant: Variant::SubgroupBlocked { rm: 8, cn: 8 }, ..random_pointwise(&mut rng) };
    assert!(!base.packable(Storage::F32), "f32 storage is never packed");
    assert!(!base.packable(Storage { x: Dtype::F16, y: Dtype::F32 }), "f32 outputs are not packed");
    assert!(!Pointwise { k: 20, ..base.clone() }.packable(Storage::F16), "input channels not a multiple of 8");
    assert!(!Pointwise { n: 12, ..base.clone() }.packable(Storage::F16), "output channels not a multiple of 8");
    let odd = Variant::SubgroupBlocked { rm: 8, cn: 1 };
    assert!(!Pointwise { variant: odd, ..base.clone() }.packable(Storage::F16), "one column per thread");
}

/// The packed-f16 depthwise kernels (8 channels per word) on random shapes with channels in
/// multiples of 8, every kernel size, stride and block they run with; and the rule.
#[test]
fn f16_packed_depthwise_random_shapes() {
    let _cost = Cost::start();
    if !has_f16() || !subgroups_of_8() {
        return;
    }
    let mut rng = Rng::new(12);
    for i in 0..12u64 {
        let j = (i / SHARE) as usize;
        let (ks, stride) = ([3, 5][j % 2], 1 + (j as u32 / 2) % 2);
        let d = Depthwise { c: 8 * (1 + rng.below(5)), ..random_depthwise_with(&mut rng, ks, stride) };
        for (_, (rm, cn)) in [(8, 4), (4, 2), (8, 1)].into_iter().enumerate().filter(|&(v, _)| takes(i, v)) {
            let q = Depthwise { variant: Variant::SubgroupBlocked { rm, cn }, packed: true, ..d.clone() };
            assert!(q.packable(Storage::F16), "{q:?} is packable");
            check_depthwise(&q, Storage::F16, 3, 2, 1300 + i);
        }
    }
    let base = Depthwise {
        c: 16,
        variant: Variant::SubgroupBlocked { rm: 8, cn: 4 },
        ..random_depthwise_with(&mut rng, 3, 1)
    };
    assert!(base.packable(Storage::F16));
    assert!(!base.packable(Storage::F32), "f32 storage is never packed");
    assert!(!Depthwise { c: 12, ..base.clone() }.packable(Storage::F16), "channels not a multiple of 8");
    assert!(!Depthwise { ks: 7, ..base.clone() }.packable(Storage::F16), "no packed 7x7 kernel");
    let rb = Variant::RegisterBlocked { rm: 8, cn: 1 };
    assert!(!Depthwise { variant: rb, ..base.clone() }.packable(Storage::F16), "not the subgroup family");
}

#[test]
fn gate_compaction_matches_reference() {
    let _cost = Cost::start();
    use gated_ssd::kernels::{run_kernel_io, GateCompact};
    let mut rng = Rng::new(7);
    for case in 0..8 {
        let n = 1 + rng.below(15);
        let thr = [0.5f32, 0.0, 1.0, 0.3, 0.7, 0.5, 0.4, 0.6][case];
        let logits: Vec<f32> = (0..n).flat_map(|_| [2.0 * rng.f(), 2.0 * rng.f(), 0.0, 0.0]).collect();
        let dims: Vec<u32> = (0..5).flat_map(|j| [10 + j, 1 + j]).collect();
        // Even cases: a gate over every frame (count "all", identity). Odd: the gate after an
        // early gate, over the slots of the frames it kept (count <= n, ascending frames).
        let source: Vec<u32> = if case % 2 == 0 {
            std::iter::once(u32::MAX).chain(0..n).collect()
        } else {
            let kept: Vec<u32> = (0..n + 5).filter(|_| rng.below(3) != 0).take(n as usize).collect();
            std::iter::once(kept.len() as u32).chain(kept).collect()
        };
        let slots_in = (source[0].min(n)) as usize;
        // Force flags per frame on cases 4.., one frame in three.
        let frames_total = n + 5;
        let forced: Vec<u32> = (0..frames_total).map(|_| u32::from(case >= 4 && rng.below(3) == 0)).collect();
        let params: Vec<u32> = [thr.to_bits(), n].into_iter().chain(forced.iter().copied()).collect();
        let k = Kernel::GateCompact(GateCompact { launches: 5 });
        let zeros = vec![0u8; 64 * 4];
        let t = std::time::Instant::now();
        let inputs: [&[u8]; 8] = [
            bytes(&logits),
            bytemuck::cast_slice(&params),
            bytemuck::cast_slice(&dims),
            bytemuck::cast_slice(&source),
            &zeros,
            &zeros,
            &zeros,
            &zeros[..60],
        ];
        let out = run_kernel_io(&ctx(), &k, &inputs, 1).expect("runs");
        count(&k.shader().name(), t);
        let as_u32 = |b: &[u8]| bytemuck::cast_slice::<u8, u32>(b).to_vec();
        let (frames, slots, info, args) = (as_u32(&out[0]), as_u32(&out[1]), as_u32(&out[2]), as_u32(&out[3]));
        // Reference: the host's rule, p = softmax(l)[1] > thr or forced, in slot order.
        let keep: Vec<(u32, u32)> = (0..slots_in)
            .filter(|&s| {
                let (l0, l1) = (logits[4 * s] as f64, logits[4 * s + 1] as f64);
                1.0 / (1.0 + (l0 - l1).exp()) > thr as f64 || forced[source[1 + s] as usize] != 0
            })
            .map(|s| (source[1 + s], s as u32))
            .collect();
        let kk = keep.len();
        let want_frames: Vec<u32> = keep.iter().map(|k| k.0).collect();
        let want_slots: Vec<u32> = keep.iter().map(|k| k.1).collect();
        assert_eq!(info[0] as usize, kk, "case {case}: count");
        assert_eq!(&info[1..1 + kk], &want_frames[..], "case {case}: info list");
        assert_eq!(&frames[..kk], &want_frames[..], "case {case}: frames list");
        assert_eq!(&slots[..kk], &want_slots[..], "case {case}: slots list");
        for j in 0..5 {
            assert_eq!(&args[3 * j..3 * j + 3], &[dims[2 * j], dims[2 * j + 1], kk as u32], "case {case}: args {j}");
        }
    }
}
