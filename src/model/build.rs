//! The builder: a weights file -> the graph's kernel launches over named tensors. Every tensor
//! name comes from one table (torchvision's `state_dict()` naming), every shape is checked,
//! BatchNorm is folded into the convolution before it, weights are converted to the kernels'
//! layouts, and each launch's kernel and block come from the [`Selector`].

use super::graph::{Bind, FrameSet, Graph, Io, Op, Stage, TensorDesc, WeightRange};
use super::layout::{depthwise_layout, gemm_layout, linear_layout, pad_vec};
use super::meta::model_info;
use crate::arch::{self, Arch, EARLY_TAP, EXTRAS, HEAD_CHANNELS, INPUT_SIZE, STEM_CHANNELS, TAP_FEATURES};
use crate::error::{Result, WeightsProblem};
use crate::kernels::{
    pad4, Act, Conv2d, Depthwise, DepthwiseProject, Dtype, ExpandDepthwise, Kernel, KernelProfile, Linear, Pointwise,
    Preprocess, Rule, Selector, Storage, Tuning,
};
use crate::weights::WeightFile;

struct Builder<'a> {
    wf: &'a WeightFile,
    arch: &'static Arch,
    sel: &'a Selector,
    /// Storage of feature maps (f16 storage: [`Dtype::F16`]).
    maps: Dtype,
    tensors: Vec<TensorDesc>,
    ops: Vec<Op>,
    weights: Vec<f32>,
    /// The stage backbone ops go to: [`Stage::Late`] after the early gate.
    stage: Stage,
    /// With an early gate: the first tensor of features.6..8 (earlier ones are per frame).
    late_from: Option<usize>,
}

/// Per-slot vectors: `parts` of them per slot (a pool's partial means), added by the linear
/// layer that reads them.
#[derive(Clone, Copy)]
struct Vectors {
    t: usize,
    parts: u32,
}

/// A feature map flowing through the builder.
#[derive(Clone, Copy)]
struct Fm {
    t: usize,
    h: u32,
    w: u32,
    c: u32,
}

impl<'a> Builder<'a> {
    fn tensor(&mut self, name: &str, floats: usize, pinned: bool) -> usize {
        self.tensors.push(TensorDesc { name: name.to_string(), floats, pinned, dtype: Dtype::F32 });
        self.tensors.len() - 1
    }

    fn fm(&mut self, name: &str, h: u32, w: u32, c: u32) -> Fm {
        let t = self.tensor(name, (h * w * pad4(c)) as usize, false);
        self.tensors[t].dtype = self.maps;
        Fm { t, h, w, c }
    }

    fn upload(&mut self, data: Vec<f32>) -> Bind {
        let offset = self.weights.len().div_ceil(64) * 64;
        self.weights.resize(offset, 0.0);
        let len = data.len();
        self.weights.extend(data);
        Bind::Weight(WeightRange { offset, len })
    }

    fn op(&mut self, name: &str, stage: Stage, kernel: Kernel, rule: Rule, mut binds: Vec<Bind>) {
        // A late op reading a per-frame map (features.6.0 reading features.5) reads it through
        // the early gate's list; no other late binding reaches back before the early gate.
        if let (Stage::Late, Some(first), Some(Bind::Tensor(x))) = (stage, self.late_from, binds.first().copied()) {
            if x < first {
                for b in binds.iter_mut() {
                    if *b == Bind::Frames(FrameSet::Identity) {
                        *b = Bind::Frames(FrameSet::Early);
                    }
                }
            }
            debug_assert!(binds[1..].iter().all(|b| !matches!(b, Bind::Tensor(t) if *t < first)), "{name}");
        }
        let dtype = |b: Option<&Bind>| match b {
            Some(Bind::Tensor(t)) => self.tensors[*t].dtype,
            _ => Dtype::F32,
        };
        // Host inputs (the preprocess's pixels) are f32 tensors, so they give `x: F32` too.
        let storage = Storage { x: dtype(binds.first()), y: dtype(binds.last()) };
        self.ops.push(Op { name: name.to_string(), stage, kernel, storage, binds, rule });
    }

    /// How a layer reading map `x` and writing map `y` stores them.
    fn storage(&self, x: Fm, y: Fm) -> Storage {
        Storage { x: self.tensors[x.t].dtype, y: self.tensors[y.t].dtype }
    }

    fn take(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        self.wf.take(name, shape)
    }

    /// Conv weight `prefix.0.weight` [cout, cin/groups, k, k] with BatchNorm `prefix.1` folded:
    /// returns (weight in torch layout, bias).
    fn conv_bn(&self, prefix: &str, cout: u32, cin_g: u32, k: u32) -> Result<(Vec<f32>, Vec<f32>)> {
        let co = cout as usize;
        let mut w = self.take(&format!("{prefix}.0.weight"), &[co, cin_g as usize, k as usize, k as usize])?;
        let gamma = self.take(&format!("{prefix}.1.weight"), &[co])?;
        let beta = self.take(&format!("{prefix}.1.bias"), &[co])?;
        let mean = self.take(&format!("{prefix}.1.running_mean"), &[co])?;
        let var = self.take(&format!("{prefix}.1.running_var"), &[co])?;
        if let Some(i) = var.iter().position(|v| *v < 0.0) {
            return Err(self.wf.err(WeightsProblem::Metadata {
                key: format!("{prefix}.1.running_var"),
                reason: format!("negative variance {} at channel {i}", var[i]),
            }));
        }
        let per = w.len() / co;
        let mut bias = vec![0f32; co];
        for c in 0..co {
            let s = gamma[c] as f64 / (var[c] as f64 + self.arch.bn_eps).sqrt();
            for v in &mut w[c * per..(c + 1) * per] {
                *v = (*v as f64 * s) as f32;
            }
            bias[c] = (beta[c] as f64 - mean[c] as f64 * s) as f32;
        }
        Ok((w, bias))
    }

    /// Plain conv with bias: `prefix.weight`, `prefix.bias`.
    fn conv_bias(&self, prefix: &str, cout: u32, cin: u32, k: u32) -> Result<(Vec<f32>, Vec<f32>)> {
        let w = self.take(&format!("{prefix}.weight"), &[cout as usize, cin as usize, k as usize, k as usize])?;
        let b = self.take(&format!("{prefix}.bias"), &[cout as usize])?;
        Ok((w, b))
    }

    #[allow(clippy::too_many_arguments)]
    fn pointwise(
        &mut self,
        name: &str,
        stage: Stage,
        x: Fm,
        frames: FrameSet,
        (w, b): (Vec<f32>, Vec<f32>),
        cout: u32,
        act: Act,
        scale: Option<usize>,
        residual: Option<Fm>,
    ) -> Fm {
        let y = self.fm(name, x.h, x.w, cout);
        let storage = self.storage(x, y);
        let mut p = Pointwise {
            m: x.h * x.w,
            k: x.c,
            n: cout,
            act,
            scale: scale.is_some(),
            residual: residual.is_some(),
            variant: crate::kernels::Variant::Tiled,
            packed: false,
        };
        // Packed weights are f16: a folded weight beyond f16's range keeps the f32 kernel.
        let f16_weights = w.iter().all(|v| v.abs() <= half::f16::MAX.to_f32());
        let rule = self.sel.pointwise(&mut p, storage, f16_weights);
        let wb = self.upload(p.weight_buffer(gemm_layout(&w, cout, x.c, 1, 1)));
        let bb = self.upload(pad_vec(&b, pad4(cout) as usize));
        let kernel = Kernel::Pointwise(p);
        let binds = vec![
            Bind::Tensor(x.t),
            wb,
            bb,
            scale.map_or(Bind::Unused, Bind::Tensor),
            residual.map_or(Bind::Unused, |r| Bind::Tensor(r.t)),
            Bind::Frames(frames),
            Bind::Tensor(y.t),
        ];
        self.op(name, stage, kernel, rule, binds);
        y
    }

    /// Dense conv writing an NHWC feature map.
    #[allow(clippy::too_many_arguments)]
    fn conv(
        &mut self,
        name: &str,
        stage: Stage,
        x: Fm,
        frames: FrameSet,
        wb: (Vec<f32>, Vec<f32>),
        (cout, k, s): (u32, u32, u32),
        geom: (u32, u32),
        act: Act,
    ) -> Fm {
        // Every map is square (fixed 300x300 input), so one geometry serves both axes.
        let (ho, pad) = geom;
        let wo = ho;
        let y = self.fm(name, ho, wo, cout);
        let (variant, rule) = self.sel.dense(ho * wo, cout);
        let kern = Conv2d {
            h: x.h,
            w: x.w,
            ci: x.c,
            ho,
            wo,
            kh: k,
            kw: k,
            stride: s,
            pad_t: pad,
            pad_l: pad,
            co: cout,
            act,
            out_frame: ho * wo * pad4(cout),
            out_offset: 0,
            out_pix: pad4(cout),
            split: cout,
            out2_offset: 0,
            out2_pix: 0,
            variant,
        };
        self.conv_into(name, stage, x, frames, wb, (kern, rule), y.t);
        y
    }

    #[allow(clippy::too_many_arguments)]
    fn conv_into(
        &mut self,
        name: &str,
        stage: Stage,
        x: Fm,
        frames: FrameSet,
        (w, b): (Vec<f32>, Vec<f32>),
        (kern, rule): (Conv2d, Rule),
        out: usize,
    ) {
        let wb = self.upload(gemm_layout(&w, kern.co, x.c, kern.kh, kern.kw));
        let bb = self.upload(pad_vec(&b, pad4(kern.co) as usize));
        self.op(
            name,
            stage,
            Kernel::Conv2d(kern),
            rule,
            vec![Bind::Tensor(x.t), wb, bb, Bind::Frames(frames), Bind::Tensor(out)],
        );
    }

    /// Output height, width and padding of a `k` x `k` depthwise conv at stride `s` over `x`.
    fn depthwise_geometry(&self, x: Fm, k: u32, s: u32) -> (u32, u32, u32) {
        let (ho, pad) = self.arch.conv_geometry(x.h, k, s);
        let (wo, _) = self.arch.conv_geometry(x.w, k, s);
        (ho, wo, pad)
    }

    /// Depthwise conv `prefix` over `c` channels with BatchNorm folded, uploaded in the depthwise
    /// layout: (weights, bias).
    fn depthwise_weights(&mut self, prefix: &str, c: u32, k: u32) -> Result<(Bind, Bind)> {
        let (w, b) = self.conv_bn(prefix, c, 1, k)?;
        Ok((self.upload(depthwise_layout(&w, c, k)), self.upload(pad_vec(&b, pad4(c) as usize))))
    }

    fn depthwise(&mut self, prefix: &str, x: Fm, k: u32, s: u32) -> Result<Fm> {
        let (wb, bb) = self.depthwise_weights(prefix, x.c, k)?;
        let (ho, wo, pad) = self.depthwise_geometry(x, k, s);
        let y = self.fm(prefix, ho, wo, x.c);
        let mut d = Depthwise {
            h: x.h,
            w: x.w,
            c: x.c,
            ho,
            wo,
            ks: k,
            stride: s,
            pad_t: pad,
            pad_l: pad,
            act: self.arch.act,
            variant: crate::kernels::Variant::Tiled,
            packed: false,
        };
        let rule = self.sel.depthwise(&mut d, self.storage(x, y));
        let kernel = Kernel::Depthwise(d);
        self.op(
            prefix,
            self.stage,
            kernel,
            rule,
            vec![Bind::Tensor(x.t), wb, bb, Bind::Frames(FrameSet::Identity), Bind::Tensor(y.t)],
        );
        Ok(y)
    }

    /// An MBConv block's expand conv (`block.0`) and depthwise conv (`block.1`) as one launch
    /// named `block.0+1`, writing the depthwise output map `block.1`, where a fused shader
    /// exists for the block (`None`: run them as two kernels).
    fn expand_depthwise(&mut self, prefix: &str, x: Fm, cexp: u32, k: u32, s: u32) -> Result<Option<Fm>> {
        let (ho, wo, pad) = self.depthwise_geometry(x, k, s);
        let Some(kern) = ExpandDepthwise::new(x.h, x.w, x.c, cexp, (ho, wo), k, s, (pad, pad), self.arch.act) else {
            return Ok(None);
        };
        let (we, be) = self.conv_bn(&format!("{prefix}.block.0"), cexp, x.c, 1)?;
        let (web, beb) =
            (self.upload(gemm_layout(&we, cexp, x.c, 1, 1)), self.upload(pad_vec(&be, pad4(cexp) as usize)));
        let (wdb, bdb) = self.depthwise_weights(&format!("{prefix}.block.1"), cexp, k)?;
        let y = self.fm(&format!("{prefix}.block.1"), ho, wo, cexp);
        let binds = vec![Bind::Tensor(x.t), web, beb, wdb, bdb, Bind::Frames(FrameSet::Identity), Bind::Tensor(y.t)];
        let name = format!("{prefix}.block.0+1");
        self.op(&name, self.stage, Kernel::ExpandDepthwise(kern), Rule::FusedExpand, binds);
        Ok(Some(y))
    }

    /// Mean over pixels: NHWC map -> one vector per slot, as the partial means of the pool's
    /// pixel ranges, which the linear layer that reads them adds.
    fn pool(&mut self, name: &str, stage: Stage, x: Fm) -> Vectors {
        let (pool, rule) = self.sel.pool(x.h * x.w, x.c);
        let parts = pool.parts;
        let y = self.tensor(name, (pad4(x.c) * parts) as usize, false);
        self.op(
            name,
            stage,
            Kernel::PoolMean(pool),
            rule,
            vec![Bind::Tensor(x.t), Bind::Frames(FrameSet::Identity), Bind::Tensor(y)],
        );
        Vectors { t: y, parts }
    }

    #[allow(clippy::too_many_arguments)]
    fn linear(
        &mut self,
        name: &str,
        stage: Stage,
        x: Vectors,
        w: Vec<f32>,
        b: Vec<f32>,
        i: u32,
        o: u32,
        act: Act,
        pinned: bool,
    ) -> usize {
        let y = self.tensor(name, pad4(o) as usize, pinned);
        let wb = self.upload(linear_layout(&w, o, i));
        let bb = self.upload(b);
        let binds = vec![Bind::Tensor(x.t), wb, bb, Bind::Tensor(y)];
        self.op(name, stage, Kernel::Linear(Linear { i, o, act, parts: x.parts }), Rule::Only, binds);
        y
    }

    /// An MBConv block's expand conv (`block.0`, 1x1 to `cexp` channels, BN folded, act).
    fn expand(&mut self, prefix: &str, x: Fm, cexp: u32) -> Result<Fm> {
        let p = format!("{prefix}.block.0");
        let wb = self.conv_bn(&p, cexp, x.c, 1)?;
        Ok(self.pointwise(&p, self.stage, x, FrameSet::Identity, wb, cexp, self.arch.act, None, None))
    }

    /// Whether an MBConv block runs its depthwise and projection convs as one launch
    /// ([`DepthwiseProject`]): the subgroup family with fusion on, no SE, a 3x3 stride-1
    /// depthwise conv keeping the map's size (padding 1), a projection of at most `MAX_N4`
    /// vec4s, f32 maps.
    fn fuses_depthwise_project(&self, x: Fm, k: u32, s: u32, cout: u32) -> bool {
        self.sel.fuses()
            && !self.arch.se
            && (k, s) == (3, 1)
            && self.depthwise_geometry(x, 3, 1) == (x.h, x.w, 1)
            && pad4(cout) / 4 <= DepthwiseProject::MAX_N4
            && self.maps == Dtype::F32
    }

    /// An MBConv block (expand conv, if any, as its own launch) whose depthwise and projection
    /// convs run as one launch named `block.{d}+{d+1}`, writing the projection's map.
    fn depthwise_project(&mut self, prefix: &str, x: Fm, expand: u32, cexp: u32, cout: u32) -> Result<Fm> {
        let (din, d) = if expand != 1 { (self.expand(prefix, x, cexp)?, 1) } else { (x, 0) };
        let (dname, pname) = (format!("{prefix}.block.{d}"), format!("{prefix}.block.{}", d + 1));
        let (wdb, bdb) = self.depthwise_weights(&dname, din.c, 3)?;
        let (w, b) = self.conv_bn(&pname, cout, din.c, 1)?;
        let wpb = self.upload(gemm_layout(&w, cout, din.c, 1, 1));
        let bpb = self.upload(pad_vec(&b, pad4(cout) as usize));
        let y = self.fm(&pname, din.h, din.w, cout);
        let residual = (x.c == cout).then_some(x);
        let kern = DepthwiseProject {
            h: din.h,
            w: din.w,
            c: din.c,
            pad: 1,
            act: self.arch.act,
            n: cout,
            residual: residual.is_some(),
        };
        let binds = vec![
            Bind::Tensor(din.t),
            wdb,
            bdb,
            wpb,
            bpb,
            residual.map_or(Bind::Unused, |r| Bind::Tensor(r.t)),
            Bind::Frames(FrameSet::Identity),
            Bind::Tensor(y.t),
        ];
        let name = format!("{dname}+{}", d + 1);
        self.op(&name, self.stage, Kernel::DepthwiseProject(kern), Rule::FusedProject, binds);
        Ok(y)
    }

    fn mbconv(&mut self, prefix: &str, x: Fm, expand: u32, k: u32, s: u32, cout: u32) -> Result<Fm> {
        let cexp = x.c * expand;
        let fused = if expand != 1 && self.sel.fuses() { self.expand_depthwise(prefix, x, cexp, k, s)? } else { None };
        if fused.is_none() && self.fuses_depthwise_project(x, k, s, cout) {
            return self.depthwise_project(prefix, x, expand, cexp, cout);
        }
        // `h`: the depthwise output; `idx`: the index of the next layer in `block`.
        let (h, mut idx) = match fused {
            Some(y) => (y, 2),
            None if expand != 1 => {
                let e = self.expand(prefix, x, cexp)?;
                (self.depthwise(&format!("{prefix}.block.1"), e, k, s)?, 2)
            }
            None => (self.depthwise(&format!("{prefix}.block.0"), x, k, s)?, 1),
        };
        let mut scale = None;
        if self.arch.se {
            let p = format!("{prefix}.block.{idx}");
            let sq = self.wf.shape(&format!("{p}.fc1.weight"))?.first().copied().unwrap_or(0) as u32;
            let pooled = self.pool(&format!("{p}.avgpool"), self.stage, h);
            let (w1, b1) = self.conv_bias(&format!("{p}.fc1"), sq, cexp, 1)?;
            let s1 = self.linear(&format!("{p}.fc1"), self.stage, pooled, w1, b1, cexp, sq, Act::Silu, false);
            let (w2, b2) = self.conv_bias(&format!("{p}.fc2"), cexp, sq, 1)?;
            let s1 = Vectors { t: s1, parts: 1 };
            scale = Some(self.linear(&format!("{p}.fc2"), self.stage, s1, w2, b2, sq, cexp, Act::Sigmoid, false));
            idx += 1;
        }
        let p = format!("{prefix}.block.{idx}");
        let wb = self.conv_bn(&p, cout, cexp, 1)?;
        let residual = (s == 1 && x.c == cout).then_some(x);
        Ok(self.pointwise(&p, self.stage, h, FrameSet::Identity, wb, cout, Act::None, scale, residual))
    }
}

/// Build the whole graph from a weights file (tiled kernels).
pub fn build(wf: &WeightFile) -> Result<Graph> {
    build_stored(wf, KernelProfile::Tiled, Dtype::F32)
}

/// Build the whole graph with the kernel family `profile` and its built-in rules, with feature
/// maps stored as `maps` (f16 storage: [`Dtype::F16`]; gate logits, head outputs and pooled
/// vectors stay f32). Pools reduce with subgroup operations in the subgroup family, through
/// workgroup memory otherwise ([`build_for`] decides that from the device).
pub fn build_stored(wf: &WeightFile, profile: KernelProfile, maps: Dtype) -> Result<Graph> {
    let subgroups = profile == KernelProfile::RegisterBlockedSubgroup;
    build_for(wf, &Selector::new(profile, Tuning::default(), subgroups), maps)
}

/// Build the whole graph from a weights file, every launch's kernel and block chosen by `sel`,
/// with feature maps stored as `maps`; with the file's early gate where it has one.
pub fn build_for(wf: &WeightFile, sel: &Selector, maps: Dtype) -> Result<Graph> {
    build_graph(wf, sel, maps, true)
}

/// [`build_for`], with the file's early gate (`gate_early.*`) only when `cascade` is set;
/// without, a file that has one builds the graph of a file without it.
pub fn build_graph(wf: &WeightFile, sel: &Selector, maps: Dtype, cascade: bool) -> Result<Graph> {
    let (num_classes, gate_width) = head_widths(wf)?;
    let mut info = model_info(wf, num_classes, gate_width)?;
    info.early_gate_width = early_width(wf)?;
    let arch = arch::arch_by_name(info.arch).expect("model_info returns a known arch");
    let mut b = Builder {
        wf,
        arch,
        sel,
        maps,
        tensors: Vec::new(),
        ops: Vec::new(),
        weights: Vec::new(),
        stage: Stage::Backbone,
        late_from: None,
    };
    let (pixels, lambdas, input) = b.preprocess(&info);
    let early = info.early_gate_width.filter(|_| cascade);
    if let (Some(w), None) = (info.early_gate_width, early) {
        skip_early_gate(wf, w)?;
    }
    let (taps, early_gate_logits) = b.backbone(input, early)?;
    let gate_logits = b.gate("gate", Stage::Gate, taps[2], gate_width)?;
    let maps = b.extras(&taps)?;
    let (heads, num_anchors, (loc_floats, conf_floats)) = b.heads(&maps, num_classes)?;
    wf.check_all_used(arch.name)?;
    let io = Io { pixels, lambdas, gate_logits, early_gate_logits, heads, loc_floats, conf_floats };
    Ok(Graph { info, tensors: b.tensors, ops: b.ops, weights: b.weights, io, num_anchors })
}

/// The early gate's width, when the file has `gate_early.*` (shape-checked).
fn early_width(wf: &WeightFile) -> Result<Option<u32>> {
    const NAME: &str = "gate_early.conv.weight";
    if !wf.contains(NAME) {
        return Ok(None);
    }
    let cin = arch::EFFICIENTNET_B0.stages[EARLY_TAP - 1].cout as usize;
    let shape = wf.shape(NAME)?;
    if shape.len() != 4 || shape[0] == 0 || shape[1..] != [cin, 1, 1] {
        let expected = format!("[early_gate_width, {cin}, 1, 1]");
        return Err(wf.err(WeightsProblem::Shape { tensor: NAME.into(), expected, found: shape.to_vec() }));
    }
    Ok(Some(shape[0] as u32))
}

/// Read (and so check) the early gate's tensors without building it.
fn skip_early_gate(wf: &WeightFile, width: u32) -> Result<()> {
    let (w, cin) = (width as usize, arch::EFFICIENTNET_B0.stages[EARLY_TAP - 1].cout as usize);
    wf.take("gate_early.conv.weight", &[w, cin, 1, 1])?;
    wf.take("gate_early.conv.bias", &[w])?;
    wf.take("gate_early.fc.weight", &[2, w])?;
    wf.take("gate_early.fc.bias", &[2])?;
    Ok(())
}

/// Widths read from shapes: classes from the first classification head, gate width from the
/// gate's conv.
fn head_widths(wf: &WeightFile) -> Result<(usize, u32)> {
    let cls0 = wf.shape("head.classification_head.module_list.0.weight")?;
    // The whole shape is checked before the class count is used, so a malformed head never
    // makes the loader build class names for it. Both archs give tap 0 the same width.
    let a0 = arch::anchors_per_location(0) as usize;
    let tap0 = arch::EFFICIENTNET_B0.stages[TAP_FEATURES[0] - 1].cout as usize;
    if cls0.len() != 4 || cls0[0] % a0 != 0 || cls0[0] / a0 < 2 || cls0[1..] != [tap0, 3, 3] {
        return Err(wf.err(WeightsProblem::Shape {
            tensor: "head.classification_head.module_list.0.weight".into(),
            expected: format!("[{a0}*num_classes (num_classes >= 2), {tap0}, 3, 3]"),
            found: cls0.to_vec(),
        }));
    }
    let num_classes = cls0[0] / a0;
    let gshape = wf.shape("gate.conv.weight")?;
    if gshape.len() != 4 || gshape[0] == 0 {
        return Err(wf.err(WeightsProblem::Shape {
            tensor: "gate.conv.weight".into(),
            expected: format!("[gate_width, {HEAD_CHANNELS}, 1, 1]"),
            found: gshape.to_vec(),
        }));
    }
    Ok((num_classes, gshape[0] as u32))
}

impl Builder<'_> {
    /// Host-gathered pixels -> normalised 300x300 NHWC: (pixels, lambdas, input map).
    fn preprocess(&mut self, info: &super::ModelInfo) -> (usize, usize, Fm) {
        let s = INPUT_SIZE;
        let pixels = self.tensor("pixels", (4 * s * s) as usize, true);
        let lambdas = self.tensor("lambdas", (2 * s) as usize, true);
        let input = self.fm("input", s, s, 3);
        self.op(
            "preprocess",
            Stage::Preprocess,
            Kernel::Preprocess(Preprocess { oh: s, ow: s, mean: info.image_mean, std: info.image_std }),
            Rule::Only,
            vec![Bind::Tensor(pixels), Bind::Tensor(lambdas), Bind::Tensor(input.t)],
        );
        (pixels, lambdas, input)
    }

    /// Stem, the MBConv stages and `features.8`: the three taps the heads read. With
    /// `early_width`, the early gate on the features.5 tap follows features.5 and the rest runs
    /// as [`Stage::Late`]; its logits are returned too.
    fn backbone(&mut self, input: Fm, early_width: Option<u32>) -> Result<(Vec<Fm>, Option<usize>)> {
        let arch = self.arch;
        let (stem_hw, stem_pad) = arch.conv_geometry(INPUT_SIZE, 3, 2);
        let wb = self.conv_bn("backbone.features.0", STEM_CHANNELS, 3, 3)?;
        let stem = (STEM_CHANNELS, 3, 2);
        let mut x = self.conv(
            "backbone.features.0",
            Stage::Backbone,
            input,
            FrameSet::Identity,
            wb,
            stem,
            (stem_hw, stem_pad),
            arch.act,
        );
        let (mut taps, mut early) = (Vec::new(), None);
        for (si, st) in arch.stages.iter().enumerate() {
            for j in 0..st.repeats {
                let stride = if j == 0 { st.stride } else { 1 };
                x = self.mbconv(
                    &format!("backbone.features.{}.{j}", si + 1),
                    x,
                    st.expand,
                    st.kernel,
                    stride,
                    st.cout,
                )?;
            }
            if TAP_FEATURES.contains(&(si + 1)) {
                taps.push(x);
            }
            if let (EARLY_TAP, Some(width)) = (si + 1, early_width) {
                early = Some(self.gate("gate_early", Stage::EarlyGate, x, width)?);
                (self.stage, self.late_from) = (Stage::Late, Some(self.tensors.len()));
            }
        }
        let last = arch.stages.last().map_or(STEM_CHANNELS, |s| s.cout);
        let wb = self.conv_bn("backbone.features.8", HEAD_CHANNELS, last, 1)?;
        let (name, frames, stage) = ("backbone.features.8", FrameSet::Identity, self.stage);
        taps.push(self.pointwise(name, stage, x, frames, wb, HEAD_CHANNELS, arch.act, None, None));
        Ok((taps, early))
    }

    /// A gate (`gate` on the last tap, `gate_early` on the features.5 tap): 1x1 conv + SiLU,
    /// global mean, dense to 2 logits.
    fn gate(&mut self, prefix: &str, stage: Stage, tap: Fm, width: u32) -> Result<usize> {
        let conv = format!("{prefix}.conv");
        let wb = self.conv_bias(&conv, width, tap.c, 1)?;
        let g = self.pointwise(&conv, stage, tap, FrameSet::Identity, wb, width, Act::Silu, None, None);
        let pooled = self.pool(&format!("{prefix}.pool"), stage, g);
        let fw = self.take(&format!("{prefix}.fc.weight"), &[2, width as usize])?;
        let fb = self.take(&format!("{prefix}.fc.bias"), &[2])?;
        Ok(self.linear(&format!("{prefix}.fc"), stage, pooled, fw, fb, width, 2, Act::None, true))
    }

    /// The SSD extras over the dispatched frames only: every map the heads read (the taps,
    /// through the compacted frame list, then the extras' compacted outputs).
    fn extras(&mut self, taps: &[Fm]) -> Result<Vec<(Fm, FrameSet)>> {
        // With an early gate the last tap has one slot per frame it passed.
        let last = if self.late_from.is_some() { FrameSet::DispatchedLate } else { FrameSet::Dispatched };
        let mut maps: Vec<(Fm, FrameSet)> =
            taps.iter().enumerate().map(|(i, t)| (*t, if i == 2 { last } else { FrameSet::Dispatched })).collect();
        let mut e = taps[2];
        let mut frames = last;
        for (i, ex) in EXTRAS.iter().enumerate() {
            let p0 = format!("backbone.extra.{i}.0");
            let wb = self.conv_bias(&p0, ex.mid, ex.cin, 1)?;
            let mid = self.pointwise(&p0, Stage::Heads, e, frames, wb, ex.mid, Act::Relu, None, None);
            let p2 = format!("backbone.extra.{i}.2");
            let wb = self.conv_bias(&p2, ex.cout, ex.mid, 3)?;
            let geom = arch::symmetric_geometry(mid.h, 3, ex.stride, ex.pad);
            e = self.conv(&p2, Stage::Heads, mid, FrameSet::Identity, wb, (ex.cout, 3, ex.stride), geom, Act::Relu);
            frames = FrameSet::Identity;
            maps.push((e, FrameSet::Identity));
        }
        Ok(maps)
    }

    /// Heads: one 3x3 conv per feature map computes both heads (box regression in output
    /// channels 0..4a, class logits after them), each written in torchvision's
    /// [frame, anchor, value] layout at the map's anchor offset. Both live in one `heads`
    /// tensor, per frame slot [bbox_regression | cls_logits]; the readback splits them.
    /// Returns (heads tensor, anchors, (loc, conf) floats per frame).
    fn heads(&mut self, maps: &[(Fm, FrameSet)], num_classes: usize) -> Result<(usize, usize, (usize, usize))> {
        let num_anchors: usize =
            maps.iter().enumerate().map(|(l, (m, _))| (m.h * m.w * arch::anchors_per_location(l)) as usize).sum();
        let nc = num_classes as u32;
        let (loc_floats, conf_floats) = (num_anchors * 4, num_anchors * num_classes);
        let heads = self.tensor("heads", loc_floats + conf_floats, true);
        let mut anchor_off = 0u32;
        for (l, (m, fs)) in maps.iter().enumerate() {
            let a = arch::anchors_per_location(l);
            let (mut w, mut bias) = self.conv_bias(&format!("head.regression_head.module_list.{l}"), a * 4, m.c, 3)?;
            let (wc, bc) = self.conv_bias(&format!("head.classification_head.module_list.{l}"), a * nc, m.c, 3)?;
            // [co][ci][kh][kw]: the class logits' filters follow the box filters.
            w.extend(wc);
            bias.extend(bc);
            let co = a * (4 + nc);
            let (variant, rule) = self.sel.dense(m.h * m.w, co);
            let kern = Conv2d {
                h: m.h,
                w: m.w,
                ci: m.c,
                ho: m.h,
                wo: m.w,
                kh: 3,
                kw: 3,
                stride: 1,
                pad_t: 1,
                pad_l: 1,
                co,
                act: Act::None,
                out_frame: (loc_floats + conf_floats) as u32,
                out_offset: anchor_off * 4,
                out_pix: a * 4,
                split: a * 4,
                out2_offset: loc_floats as u32 + anchor_off * nc,
                out2_pix: a * nc,
                variant,
            };
            let name = format!("head.module_list.{l}");
            self.conv_into(&name, Stage::Heads, *m, *fs, (w, bias), (kern, rule), heads);
            anchor_off += m.h * m.w * a;
        }
        Ok((heads, num_anchors, (loc_floats, conf_floats)))
    }
}
