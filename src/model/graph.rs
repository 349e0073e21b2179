//! The graph's types: stages, tensors, weight ranges, bindings and ops, what the builder
//! (`build.rs`) produces and the plan (`plan.rs`) turns into GPU buffers and bind groups.

use super::ModelInfo;
use crate::kernels::{Dtype, Kernel, Rule, Storage};

/// Which compute pass an op belongs to (one pass per stage, timed separately).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stage {
    Preprocess,
    /// The whole backbone, or with an early gate its part up to features.5.
    Backbone,
    /// The early gate on the features.5 tap (files with `gate_early.*`).
    EarlyGate,
    /// With an early gate: features.6..8, only for the frames it passes.
    Late,
    Gate,
    /// SSD extras and the six detection heads: only for dispatched frames.
    Heads,
}

impl Stage {
    /// In the order they run (which is also the graph's op order).
    pub const ALL: [Stage; 6] =
        [Stage::Preprocess, Stage::Backbone, Stage::EarlyGate, Stage::Late, Stage::Gate, Stage::Heads];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Preprocess => "preprocess",
            Stage::Backbone => "backbone",
            Stage::EarlyGate => "early gate",
            Stage::Late => "features.6-8",
            Stage::Gate => "gate",
            Stage::Heads => "extras+heads",
        }
    }
}

/// How the frames an op reads are indexed. With an early gate, tensors of features.6..8 and
/// the gate hold one slot per frame the early gate passed (its list's order), not per frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameSet {
    /// Slot k reads slot k.
    Identity,
    /// Slot k reads the k-th dispatched frame (the gate's compacted index buffer).
    Dispatched,
    /// Slot k reads the k-th frame the early gate passed (its compacted list).
    Early,
    /// Slot k reads the early-list slot of the k-th dispatched frame (maps of features.6..8).
    DispatchedLate,
}

/// A tensor: `floats` values per frame slot, for `max_batch` slots, each stored as `dtype`.
#[derive(Debug, Clone)]
pub struct TensorDesc {
    pub name: String,
    pub floats: usize,
    /// Written by the host (inputs) or read back by it (outputs): never aliased.
    pub pinned: bool,
    /// Feature maps take the graph's activation storage; everything else is f32.
    pub dtype: Dtype,
}

impl TensorDesc {
    /// Bytes per frame slot.
    pub fn bytes(&self) -> usize {
        self.floats * self.dtype.bytes()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WeightRange {
    /// Offset in f32 words in the weight arena (multiple of 64 = 256 bytes).
    pub offset: usize,
    pub len: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bind {
    Tensor(usize),
    Weight(WeightRange),
    Frames(FrameSet),
    /// A binding the shader declares but this op does not use.
    Unused,
}

#[derive(Debug, Clone)]
pub struct Op {
    pub name: String,
    pub stage: Stage,
    pub kernel: Kernel,
    /// Storage of the activations it reads (its first binding) and of its output.
    pub storage: Storage,
    /// In the shader's binding order, output last.
    pub binds: Vec<Bind>,
    /// The selection rule that chose its kernel and block.
    pub rule: Rule,
}

impl Op {
    pub fn output(&self) -> usize {
        match self.binds.last() {
            Some(Bind::Tensor(t)) => *t,
            _ => unreachable!("every op writes a tensor"),
        }
    }
}

/// Tensor ids the runtime needs by role.
#[derive(Debug, Clone, Copy)]
pub struct Io {
    pub pixels: usize,
    pub lambdas: usize,
    /// Per early-list slot with an early gate (per frame without).
    pub gate_logits: usize,
    /// The early gate's logits per frame, when the graph has one.
    pub early_gate_logits: Option<usize>,
    /// Per frame slot: `bbox_regression` [anchors, 4], then `cls_logits` [anchors, classes].
    pub heads: usize,
    /// Floats per frame of each part of `heads`.
    pub loc_floats: usize,
    pub conf_floats: usize,
}

#[derive(Debug, Clone)]
pub struct Graph {
    pub info: ModelInfo,
    pub tensors: Vec<TensorDesc>,
    pub ops: Vec<Op>,
    /// All weights in kernel layout, each range 256-byte aligned.
    pub weights: Vec<f32>,
    pub io: Io,
    pub num_anchors: usize,
}

/// Floats per frame of the gate logits tensor (2 logits, padded).
pub const GATE_STRIDE: usize = 4;
