//! Kernel selection: the one place that chooses the kernel family for an adapter and, for each
//! launch, its kernel and block. The built-in rules are the [`KernelProfile`] methods; a
//! [`Selector`] applies them with a plan's [`Tuning`] knobs and records the [`Rule`] that
//! decided each launch (`gated-ssd info --ops` prints them, [`KernelChoice`]).
//!
//! The rules come from per-layer measurements on lavapipe (docs/PERFORMANCE.md,
//! `examples/block_scan.rs`); every block they can pick is checked against an f64 reference in
//! `tests/kernels.rs`, on random shapes and on every real layer.

use std::fmt;

use super::{
    ceil_div, depthwise_sg_shader, pad4, wgsl, Depthwise, Dtype, ExpandDepthwise, Kernel, Pointwise, PoolMean, Storage,
};
use crate::error::{Error, Result};

/// Which family of kernels a plan uses. GPUs get workgroup-tiled kernels; CPU adapters
/// (lavapipe), where every storage load is a per-lane scalar loop, get register-blocked ones
/// that reuse each loaded value many times. Both compute the same function and are tested
/// against the same references.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Variant {
    Tiled,
    /// Each thread computes `rm` pixels x `cn` vec4 output channels (depthwise: `rm` pixels
    /// along x).
    RegisterBlocked {
        rm: u32,
        cn: u32,
    },
    /// Register-blocked, weights shared across a subgroup of exactly 8 consecutive
    /// invocations by broadcast (1x1, dense and depthwise convolutions; depthwise: `rm` pixels
    /// along x x `cn` output rows).
    SubgroupBlocked {
        rm: u32,
        cn: u32,
    },
}

/// Kernel family for a whole plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum KernelProfile {
    Tiled,
    RegisterBlocked,
    /// Register-blocked, with subgroup broadcasts for 1x1, dense and depthwise convolutions
    /// (subgroups of 8).
    RegisterBlockedSubgroup,
}

/// How the f16 plan uses the packed-f16 kernels (`Tuning::f16_packed`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Packing {
    /// No packed kernel.
    Off,
    /// Where they measured faster ([`Selector::packs_pointwise`]; depthwise: wherever it can).
    #[default]
    Measured,
    /// The packed 1x1 kernel wherever it can run.
    All,
}

/// Every tuning knob of a plan, typed. `Default` is the built-in rules; the environment
/// variables of the same meaning are read once, by [`Tuning::from_env`], when a `Detector` is
/// created without a `Tuning` of its own.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tuning {
    /// Kernel family (`GATED_SSD_KERNELS=tiled|blocked|subgroup`); `None` picks by adapter.
    /// The subgroup family is only taken where subgroups are exactly 8 wide.
    pub kernels: Option<KernelProfile>,
    /// One register block (rows 2|4|8, vec4 columns 1|2|4|8) for every 1x1 and dense layer
    /// (`GATED_SSD_RB=rm,cn`).
    pub block: Option<(u32, u32)>,
    /// The subgroup 1x1 kernel's wide column blocks, up to 16 ([`subgroup_columns`]); `false`
    /// keeps at most 8 (`GATED_SSD_PW_CN=16|8`).
    pub wide_pointwise: bool,
    /// The same for the subgroup dense kernel (`GATED_SSD_CONV_CN=16|8`).
    pub wide_dense: bool,
    /// Depthwise pixels along x per thread, 4|8 (`GATED_SSD_DW_RX`).
    pub dw_rx: Option<u32>,
    /// Subgroup depthwise output rows per thread, 1|2|4 (`GATED_SSD_DW_RY`).
    pub dw_ry: Option<u32>,
    /// The subgroup depthwise kernels in the subgroup family (`GATED_SSD_DW_SG=1|0`).
    pub dw_subgroups: bool,
    /// Feature maps stored as f16 where the adapter can (`GATED_SSD_F16=1|0`).
    pub f16: bool,
    /// Packed-f16 kernels in f16 plans (`GATED_SSD_F16_PACKED=1|0|all`).
    pub f16_packed: Packing,
    /// Fused MBConv blocks in the subgroup family (`GATED_SSD_FUSE=1|0`).
    pub fuse: bool,
    /// Pools reduced by subgroup operations where the device has them (`GATED_SSD_POOL_SG=1|0`).
    pub pool_subgroups: bool,
}

impl Default for Tuning {
    fn default() -> Self {
        Tuning {
            kernels: None,
            block: None,
            wide_pointwise: true,
            wide_dense: true,
            dw_rx: None,
            dw_ry: None,
            dw_subgroups: true,
            f16: false,
            f16_packed: Packing::Measured,
            fuse: true,
            pool_subgroups: true,
        }
    }
}

/// Allowed register block rows and columns of [`Tuning::block`].
pub const BLOCK_ROWS: [u32; 3] = [2, 4, 8];
pub const BLOCK_COLUMNS: [u32; 4] = [1, 2, 4, 8];
/// Allowed [`Tuning::dw_rx`] and [`Tuning::dw_ry`].
pub const DW_RX: [u32; 2] = [4, 8];
pub const DW_RY: [u32; 3] = [1, 2, 4];

impl Tuning {
    /// Refuses knob values no kernel is built for (the environment's are checked as they are
    /// parsed, naming the variable; these name the field).
    pub fn validate(&self) -> Result<()> {
        let bad = |option, reason: String| Err(Error::InvalidOption { option, reason });
        if let Some((rm, cn)) = self.block {
            if !BLOCK_ROWS.contains(&rm) || !BLOCK_COLUMNS.contains(&cn) {
                return bad("Tuning::block", format!("{rm},{cn}: rows 2|4|8, columns 1|2|4|8"));
            }
        }
        if let Some(rx) = self.dw_rx.filter(|v| !DW_RX.contains(v)) {
            return bad("Tuning::dw_rx", format!("{rx}: 4 or 8"));
        }
        if let Some(ry) = self.dw_ry.filter(|v| !DW_RY.contains(v)) {
            return bad("Tuning::dw_ry", format!("{ry}: 1, 2 or 4"));
        }
        Ok(())
    }
}

impl KernelProfile {
    /// Register-blocked on CPU adapters (with subgroup broadcasts when their subgroups are
    /// exactly 8 wide), tiled elsewhere.
    pub fn for_adapter(report: &crate::AdapterReport) -> Self {
        family(report, None).0
    }

    /// The kernel for a 1x1 or dense convolution of `m` pixels and `n` output channels, with
    /// at most 8 vec4 columns per thread (the packed 1x1 kernel's blocks).
    pub fn conv_variant(self, m: u32, n: u32) -> Variant {
        self.lift(self.blocked(m, n))
    }

    /// The kernel for a 1x1 convolution of `m` pixels and `n` output channels that does not
    /// run packed. Like [`KernelProfile::conv_variant`], except that the subgroup family's 1x1
    /// kernel takes up to 16 vec4 columns per thread, split evenly ([`subgroup_columns`]).
    pub fn pointwise_variant(self, m: u32, n: u32) -> Variant {
        self.wide_columns(m, n)
    }

    /// The kernel for a dense KxK convolution (stem, extras, heads) of `m` output pixels and
    /// `n` output channels: the same wide, even column blocks as the 1x1 kernel in the subgroup
    /// family (conv2d_sg takes up to `wgsl::MAX_CN_SG` too).
    pub fn dense_variant(self, m: u32, n: u32) -> Variant {
        self.wide_columns(m, n)
    }

    /// Depthwise on an output `wo` pixels wide: `rm` output pixels along x per thread; with
    /// subgroups of 8 the lanes of a subgroup share a channel and its tap weights.
    pub fn depthwise_variant(self, wo: u32) -> Variant {
        Selector::new(self, Tuning::default(), false).depthwise_block(wo).0
    }

    /// `conv_variant`, with the subgroup family's columns from [`subgroup_columns`].
    fn wide_columns(self, m: u32, n: u32) -> Variant {
        match self.conv_variant(m, n) {
            Variant::SubgroupBlocked { rm, .. } => Variant::SubgroupBlocked { rm, cn: subgroup_columns(pad4(n) / 4) },
            v => v,
        }
    }

    /// A register block as this family runs it: by subgroup broadcast in the subgroup family.
    fn lift(self, v: Variant) -> Variant {
        match (self, v) {
            (KernelProfile::RegisterBlockedSubgroup, Variant::RegisterBlocked { rm, cn }) => {
                Variant::SubgroupBlocked { rm, cn }
            }
            (_, v) => v,
        }
    }

    /// The register block (or tiling) for a layer of `m` pixels and `n` output channels.
    fn blocked(self, m: u32, n: u32) -> Variant {
        if self == KernelProfile::Tiled {
            return Variant::Tiled;
        }
        let n4 = pad4(n) / 4;
        // Pixels per lane: 8, or 4 below 64 pixels; in the subgroup family 2 on maps of
        // at most 16 pixels (the 3x3 and 1x1 extras and heads), where a subgroup's 32
        // would be mostly past the map: on lavapipe those rows still cost their loads
        // and FMAs, while the weight loads, shared by the subgroup, stay the same. (The
        // plain family loads its own weights per thread, so fewer rows would cost it.)
        let rm = if m >= 64 {
            8
        } else if m > 16 || self != KernelProfile::RegisterBlockedSubgroup {
            4
        } else {
            2
        };
        // Subgroup kernels load a weight block once per 8 lanes, so wider column blocks
        // pay: each activation load then feeds 4*cn FMAs. Measured per layer on lavapipe
        // (docs/PERFORMANCE.md, `examples/block_scan.rs`): 8 columns win from 24 channels
        // up (4 x 8 over 4 x 4 on the small extras and heads too), 4 below; the plain
        // family keeps its measured 8 x 2.
        let cn = match self {
            KernelProfile::RegisterBlockedSubgroup if n4 >= 6 => 8,
            KernelProfile::RegisterBlockedSubgroup if n4 >= 3 => 4,
            _ if n4 >= 2 => 2,
            _ => 1,
        };
        Variant::RegisterBlocked { rm, cn }
    }
}

/// The family for an adapter: `requested` where it can run (the subgroup family needs
/// subgroups of exactly 8), else register-blocked on CPU adapters (with subgroup broadcasts
/// when their subgroups are exactly 8 wide), tiled elsewhere; and the reason.
pub fn family(report: &crate::AdapterReport, requested: Option<KernelProfile>) -> (KernelProfile, &'static str) {
    let sg8 = report.subgroups && report.subgroup_sizes == (8, 8);
    let cpu = report.device_type == "Cpu";
    match requested {
        Some(KernelProfile::RegisterBlockedSubgroup) if sg8 => {
            (KernelProfile::RegisterBlockedSubgroup, "Tuning::kernels (GATED_SSD_KERNELS)")
        }
        Some(p @ (KernelProfile::Tiled | KernelProfile::RegisterBlocked)) => (p, "Tuning::kernels (GATED_SSD_KERNELS)"),
        _ if cpu && sg8 => (KernelProfile::RegisterBlockedSubgroup, "CPU adapter with subgroups of exactly 8"),
        _ if cpu => (KernelProfile::RegisterBlocked, "CPU adapter"),
        _ => (KernelProfile::Tiled, "GPU adapter"),
    }
}

/// Vec4 columns per thread of the subgroup 1x1 and dense kernels for `n4` vec4 output
/// columns: the fewest column blocks of at most 16 columns, split evenly. On lavapipe every
/// activation load is a loop over the lanes, and each column block reloads the activations, so
/// fewer blocks save loads; even splits keep the FMAs on columns that exist
/// (docs/PERFORMANCE.md, "16-column 1x1 blocks" and "16-column dense blocks").
pub fn subgroup_columns(n4: u32) -> u32 {
    even_blocks(n4, wgsl::MAX_CN_SG)
}

/// The workgroup tile of the tiled family's GEMMs (`pointwise.wgsl`, and `conv2d.wgsl` as an
/// implicit GEMM) for `m` output pixels and `n4` vec4 output columns: `(TX, TK4)`, vec4 columns
/// per workgroup and vec4s of K per step. Each of the 256 threads computes 4 pixels x one vec4,
/// so a tile is `4 * 256 / TX` pixels by `TX` vec4s. Narrow layers take narrow tiles so that no
/// column of threads idles; small maps of wide layers (the 5x5, 3x3 and 1x1 extras) take 16-pixel
/// tiles 64 vec4s wide, where a 64-pixel tile would leave most rows past the map. Workgroup
/// memory stays within WebGPU's default 16 KiB: `(4 * 256 / TX + 4 * TX) * TK4` vec4s.
pub fn gemm_tile(m: u32, n4: u32) -> (u32, u32) {
    match n4 {
        0..=4 => (4, 2),
        5..=8 => (8, 4),
        _ if m <= 32 && n4 >= 32 => (64, 2),
        _ => (16, 4),
    }
}

/// Pixel ranges of a pool over `hw` pixels in the tiled family: one per 1,024 pixels, at most
/// 64. A GPU runs a few workgroups per frame otherwise (one per 64 channel vec4s), each summing
/// the whole map (the 150x150 squeeze-excitation pools: 22,500 pixels); the CPU families keep
/// one range, where lavapipe's threads already fill the cores.
pub fn pool_parts(hw: u32) -> u32 {
    ceil_div(hw, 1024).clamp(1, 64)
}

/// The size of each of the fewest blocks of at most `most` that cover `n` (at least 1), split
/// as evenly as they can be.
fn even_blocks(n: u32, most: u32) -> u32 {
    let n = n.max(1);
    ceil_div(n, ceil_div(n, most))
}

/// The rule that chose a launch's kernel and block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rule {
    /// The op has one kernel.
    Only,
    /// The tiled family: one tiled kernel per op.
    TiledFamily,
    /// [`Tuning::block`] forces one block for every 1x1 and dense layer.
    BlockOverride,
    /// The plain family's block: rows by map size, columns by width ([`KernelProfile::conv_variant`]).
    PlainBlock,
    /// Subgroup rows by map size, columns in the fewest even blocks of at most 16.
    WideColumns,
    /// Subgroup rows and columns of `conv_variant` (at most 8 columns): `Tuning::wide_*` off.
    NarrowColumns,
    /// Packed f16 where it measured faster (at least 64 input channels or no more outputs).
    PackedMeasured,
    /// Packed f16 wherever it can run (`Packing::All`).
    PackedAll,
    /// Subgroup depthwise: 4 rows, pixels along x in the fewest even blocks of at most 8.
    DepthwiseSubgroup,
    /// Depthwise block from `Tuning::dw_rx` / `dw_ry`.
    DepthwiseKnob,
    /// Plain depthwise: 8 pixels along x (subgroup kernels not in use).
    DepthwisePlain,
    /// No unrolled kernel for this kernel size and stride: a more general one runs.
    DepthwiseFallback,
    /// Packed-f16 subgroup depthwise (channels in multiples of 8).
    DepthwisePacked,
    /// Expand + depthwise in one launch (a fused file for its kernel size, stride, input).
    FusedExpand,
    /// Depthwise + projection in one launch (no SE, 3x3 stride 1, at most 8 output vec4s).
    FusedProject,
    /// Pool by subgroup operations.
    PoolSubgroup,
    /// Pool by a workgroup-memory tree (no subgroups, or `Tuning::pool_subgroups` off).
    PoolWorkgroup,
}

impl fmt::Display for Rule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Rule::Only => "the op's one kernel",
            Rule::TiledFamily => "tiled family",
            Rule::BlockOverride => "Tuning::block for every 1x1 and dense layer",
            Rule::PlainBlock => "blocked: 8 px (4 below 64 px) x 2 vec4 (1 below 2)",
            Rule::WideColumns => "blocked rows (8 / 4 below 64 / 2 to 16 px), subgroup_columns (<= 16, even)",
            Rule::NarrowColumns => "blocked rows, at most 8 columns (Tuning::wide_* off)",
            Rule::PackedMeasured => "packed f16: k >= 64 or n <= k, blocked (<= 8 columns)",
            Rule::PackedAll => "packed f16 wherever packable (Packing::All)",
            Rule::DepthwiseSubgroup => "subgroup depthwise: 4 rows, x in even blocks of <= 8 (>= 4)",
            Rule::DepthwiseKnob => "Tuning::dw_rx / dw_ry",
            Rule::DepthwisePlain => "plain depthwise: 8 px along x",
            Rule::DepthwiseFallback => "no unrolled kernel for this size and stride: general kernel",
            Rule::DepthwisePacked => "packed f16 subgroup depthwise (channels % 8 == 0)",
            Rule::FusedExpand => "fused expand + depthwise: a file for (ks, stride, input vec4s)",
            Rule::FusedProject => "fused depthwise + projection: no SE, 3x3/1, <= 8 output vec4s, f32",
            Rule::PoolSubgroup => "subgroupAdd reduction",
            Rule::PoolWorkgroup => "workgroup-memory tree",
        })
    }
}

/// The built-in rules of a kernel family with a plan's tuning knobs: what the graph builder
/// asks for every launch.
#[derive(Debug, Clone)]
pub struct Selector {
    pub profile: KernelProfile,
    pub tuning: Tuning,
    /// The device has subgroup operations (the pools use them in every family).
    pub subgroups: bool,
}

impl Selector {
    pub fn new(profile: KernelProfile, tuning: Tuning, subgroups: bool) -> Self {
        Selector { profile, tuning, subgroups }
    }

    /// The block of a 1x1 (`wide`: [`Tuning::wide_pointwise`]) or dense (`wide_dense`) layer
    /// of `m` pixels and `n` output channels; `wide` off keeps `conv_variant`'s columns.
    pub fn gemm(&self, m: u32, n: u32, wide: bool) -> (Variant, Rule) {
        let p = self.profile;
        match (p, self.tuning.block) {
            (KernelProfile::Tiled, _) => (Variant::Tiled, Rule::TiledFamily),
            (_, Some((rm, cn))) => (p.lift(Variant::RegisterBlocked { rm, cn }), Rule::BlockOverride),
            (KernelProfile::RegisterBlocked, None) => (p.conv_variant(m, n), Rule::PlainBlock),
            (KernelProfile::RegisterBlockedSubgroup, None) if wide => (p.wide_columns(m, n), Rule::WideColumns),
            (KernelProfile::RegisterBlockedSubgroup, None) => (p.conv_variant(m, n), Rule::NarrowColumns),
        }
    }

    /// The dense KxK layer's block.
    pub fn dense(&self, m: u32, n: u32) -> (Variant, Rule) {
        self.gemm(m, n, self.tuning.wide_dense)
    }

    /// Sets the 1x1 layer `p`'s block and packing for `storage`; `f16_weights` says whether
    /// its folded weights fit f16's range (packed weights are f16). The packed kernel takes
    /// the blocks of `conv_variant` (up to 8 columns); every other 1x1 layer gets the subgroup
    /// kernel's wider ones.
    pub fn pointwise(&self, p: &mut Pointwise, storage: Storage, f16_weights: bool) -> Rule {
        p.variant = self.gemm(p.m, p.n, false).0;
        p.packed = self.packs_pointwise(p, storage) && f16_weights;
        if p.packed {
            return if self.tuning.f16_packed == Packing::All { Rule::PackedAll } else { Rule::PackedMeasured };
        }
        let (v, rule) = self.gemm(p.m, p.n, self.tuning.wide_pointwise);
        p.variant = v;
        rule
    }

    /// Whether the plan should run this layer packed: where it can, and where it measured
    /// faster than the `vec4<f16>` kernel on lavapipe (docs/PERFORMANCE.md): with at least 64
    /// input channels, or no more outputs than inputs. The expand convs of the early blocks
    /// (16..40 channels in, 6x as many out) store many outputs per MAC, and there the
    /// pack2x16float of every output costs more than the halved loads save.
    /// [`Packing::Off`] turns it off, [`Packing::All`] runs every packable layer packed.
    pub fn packs_pointwise(&self, p: &Pointwise, storage: Storage) -> bool {
        match self.tuning.f16_packed {
            Packing::Off => false,
            Packing::All => p.packable(storage),
            Packing::Measured => p.packable(storage) && (p.k >= 64 || p.n <= p.k),
        }
    }

    /// Depthwise block for an output `wo` pixels wide.
    pub fn depthwise_block(&self, wo: u32) -> (Variant, Rule) {
        // 8 pixels per thread measured ~30 % faster than 4 on lavapipe (docs/PERFORMANCE.md);
        // tuning knobs: dw_rx = 4|8, dw_subgroups off for the plain kernel.
        let (rx, ry) = (self.tuning.dw_rx, self.tuning.dw_ry);
        let knob = if rx.is_some() || ry.is_some() { Some(Rule::DepthwiseKnob) } else { None };
        match self.profile {
            KernelProfile::Tiled => (Variant::Tiled, Rule::TiledFamily),
            KernelProfile::RegisterBlockedSubgroup if self.tuning.dw_subgroups => {
                // `cn` = output rows per thread (dw_ry = 1|2|4). Pixels along x: the fewest
                // blocks of at most 8, split evenly (at least 4), so that a 10-wide map takes
                // 2 x 5 pixels instead of 2 x 8 and a 19-wide one 3 x 7 instead of 3 x 8: on
                // lavapipe the pixels past the edge cost their loads and FMAs like real ones.
                let rm = rx.unwrap_or_else(|| even_blocks(wo, 8).max(4));
                (Variant::SubgroupBlocked { rm, cn: ry.unwrap_or(4) }, knob.unwrap_or(Rule::DepthwiseSubgroup))
            }
            KernelProfile::RegisterBlocked | KernelProfile::RegisterBlockedSubgroup => {
                let rule = if rx.is_some() { Rule::DepthwiseKnob } else { Rule::DepthwisePlain };
                (Variant::RegisterBlocked { rm: rx.unwrap_or(8), cn: 1 }, rule)
            }
        }
    }

    /// Sets the depthwise layer `d`'s block and packing for `storage`: the packed kernel
    /// wherever it can run, unless [`Packing::Off`] (the switch of the packed 1x1 kernel too).
    pub fn depthwise(&self, d: &mut Depthwise, storage: Storage) -> Rule {
        let (v, rule) = self.depthwise_block(d.wo);
        d.variant = v;
        d.packed = self.tuning.f16_packed != Packing::Off && d.packable(storage);
        if d.packed {
            Rule::DepthwisePacked
        } else if d.effective_variant() != v {
            Rule::DepthwiseFallback
        } else {
            rule
        }
    }

    /// Whether the plan fuses MBConv blocks: [`ExpandDepthwise::enabled`] for the family and
    /// [`Tuning::fuse`].
    pub fn fuses(&self) -> bool {
        self.tuning.fuse && ExpandDepthwise::enabled(self.profile)
    }

    /// The global pool of `hw` pixels of `c` channels: by subgroup operations where the device
    /// has them, unless [`Tuning::pool_subgroups`] is off.
    pub fn pool(&self, hw: u32, c: u32) -> (PoolMean, Rule) {
        let subgroups = self.subgroups && self.tuning.pool_subgroups;
        let parts = if self.profile == KernelProfile::Tiled { pool_parts(hw) } else { 1 };
        (PoolMean { hw, c, subgroups, parts }, if subgroups { Rule::PoolSubgroup } else { Rule::PoolWorkgroup })
    }
}

impl Pointwise {
    /// Whether the packed-f16 kernel can run this layer: f16 in and out, the subgroup family
    /// with an even number of vec4 columns per thread (each word holds two), and input and
    /// output channels in multiples of 8 (whole words; every 1x1 layer of the shipped networks).
    pub fn packable(&self, storage: Storage) -> bool {
        storage == Storage { x: Dtype::F16, y: Dtype::F16 }
            && matches!(self.variant, Variant::SubgroupBlocked { cn: 2 | 4 | 8, .. })
            && self.k > 0
            && self.n > 0
            && self.k.is_multiple_of(8)
            && self.n.is_multiple_of(8)
    }
}

impl Depthwise {
    /// The variant that runs. Eligibility: depthwise_sg is unrolled for kernel size 3 or 5 at
    /// stride 1 or 2, the register-blocked depthwise_rb for kernel sizes up to 5 at stride up
    /// to 2; anything else falls back to the generic kernel.
    pub fn effective_variant(&self) -> Variant {
        match self.variant {
            Variant::SubgroupBlocked { .. } if depthwise_sg_shader(self.ks, self.stride, false).is_some() => {
                self.variant
            }
            Variant::SubgroupBlocked { rm, .. } | Variant::RegisterBlocked { rm, .. }
                if self.ks <= wgsl::MAX_KS && self.stride <= 2 =>
            {
                Variant::RegisterBlocked { rm, cn: 1 }
            }
            _ => Variant::Tiled,
        }
    }

    /// Whether the packed-f16 kernel can run this layer: f16 in and out, the subgroup kernel
    /// (kernel size 3 or 5, stride 1 or 2) and channels in multiples of 8.
    pub fn packable(&self, storage: Storage) -> bool {
        storage == Storage { x: Dtype::F16, y: Dtype::F16 }
            && matches!(self.effective_variant(), Variant::SubgroupBlocked { .. })
            && depthwise_sg_shader(self.ks, self.stride, true).is_some()
            && self.c > 0
            && self.c.is_multiple_of(8)
    }
}

impl ExpandDepthwise {
    /// Whether the family fuses blocks at all: the subgroup family (its kernels assume
    /// subgroups of exactly 8; [`Tuning::fuse`] off runs every block as two launches). With
    /// f32 and f16 maps alike: under f16 storage the fused kernel reads and writes `vec4<f16>`
    /// and measured faster than the two launches' packed kernels too (docs/PERFORMANCE.md).
    pub fn enabled(profile: KernelProfile) -> bool {
        profile == KernelProfile::RegisterBlockedSubgroup
    }
}

/// One launch of a plan as chosen: `gated-ssd info --ops` prints these.
#[derive(Debug, Clone, PartialEq)]
pub struct KernelChoice {
    pub stage: &'static str,
    pub layer: String,
    /// The shader that runs.
    pub shader: String,
    /// The block per thread, in words (`8 px x 10 vec4`, `4 rows x 8 px`, `tiled`, ...).
    pub block: String,
    pub rule: Rule,
}

impl KernelChoice {
    pub fn new(stage: &'static str, layer: &str, kernel: &Kernel, rule: Rule) -> Self {
        KernelChoice {
            stage,
            layer: layer.to_string(),
            shader: kernel.shader().name().into_owned(),
            block: block_words(kernel),
            rule,
        }
    }
}

impl fmt::Display for KernelChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:<12} {:<42} {:<20} {:<18} {}", self.stage, self.layer, self.shader, self.block, self.rule)
    }
}

/// What one thread computes, in words.
fn block_words(kernel: &Kernel) -> String {
    let gemm = |v: Variant| match v {
        Variant::Tiled => "tiled".to_string(),
        Variant::RegisterBlocked { rm, cn } | Variant::SubgroupBlocked { rm, cn } => format!("{rm} px x {cn} vec4"),
    };
    match kernel {
        Kernel::Pointwise(p) if p.packed => format!("{} packed", gemm(p.variant)),
        Kernel::Pointwise(p) => gemm(p.variant),
        Kernel::Conv2d(c) => gemm(c.variant),
        Kernel::Depthwise(d) => match d.effective_variant() {
            Variant::Tiled => "1 px".to_string(),
            Variant::RegisterBlocked { rm, .. } => format!("{rm} px along x"),
            Variant::SubgroupBlocked { rm, cn } => format!("{cn} rows x {rm} px"),
        },
        Kernel::ExpandDepthwise(_) | Kernel::DepthwiseProject(_) => "4 rows x 8 px".to_string(),
        Kernel::PoolMean(p) if p.subgroups => format!("subgroup per vec4, {} parts", p.parts),
        Kernel::PoolMean(p) => format!("256-thread tree, {} parts", p.parts),
        Kernel::Preprocess(_) | Kernel::Linear(_) | Kernel::GateCompact(_) => "-".to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::Act;

    const SG: KernelProfile = KernelProfile::RegisterBlockedSubgroup;

    fn sel(profile: KernelProfile, tuning: Tuning) -> Selector {
        Selector::new(profile, tuning, true)
    }

    fn pointwise(m: u32, k: u32, n: u32) -> Pointwise {
        let variant = Variant::Tiled;
        Pointwise { m, k, n, act: Act::None, scale: false, residual: false, variant, packed: false }
    }

    /// The built-in rules per family, with the rule each launch reports.
    #[test]
    fn gemm_blocks_and_their_rules() {
        let d = Tuning::default();
        assert_eq!(sel(KernelProfile::Tiled, d.clone()).gemm(361, 40, true), (Variant::Tiled, Rule::TiledFamily));
        let plain = sel(KernelProfile::RegisterBlocked, d.clone());
        assert_eq!(plain.gemm(361, 40, true), (Variant::RegisterBlocked { rm: 8, cn: 2 }, Rule::PlainBlock));
        assert_eq!(plain.gemm(9, 4, true), (Variant::RegisterBlocked { rm: 4, cn: 1 }, Rule::PlainBlock));
        let sg = sel(SG, d.clone());
        assert_eq!(sg.gemm(361, 40, true), (Variant::SubgroupBlocked { rm: 8, cn: 10 }, Rule::WideColumns));
        assert_eq!(sg.gemm(361, 40, false), (Variant::SubgroupBlocked { rm: 8, cn: 8 }, Rule::NarrowColumns));
        assert_eq!(sg.gemm(36, 12, true), (Variant::SubgroupBlocked { rm: 4, cn: 3 }, Rule::WideColumns));
        assert_eq!(sg.gemm(9, 256, true), (Variant::SubgroupBlocked { rm: 2, cn: 16 }, Rule::WideColumns));
        assert_eq!(sg.dense(100, 36), (Variant::SubgroupBlocked { rm: 8, cn: 9 }, Rule::WideColumns));
        let narrow = sel(SG, Tuning { wide_dense: false, ..d.clone() });
        assert_eq!(narrow.dense(100, 36), (Variant::SubgroupBlocked { rm: 8, cn: 8 }, Rule::NarrowColumns));
    }

    /// Every tile of the tiled GEMMs fits WebGPU's default 16 KiB of workgroup memory and
    /// gives each of the 256 threads one vec4 column of 4 pixels; narrow layers and small maps
    /// get their own tiles.
    #[test]
    fn gemm_tiles_fit_workgroup_memory() {
        for m in [1, 9, 25, 32, 33, 100, 361, 5625, 22500] {
            for n4 in 1..=400 {
                let (tx, tk4) = gemm_tile(m, n4);
                let (rows, vec4s) = (4 * (256 / tx), (4 * (256 / tx) + 4 * tx) * tk4);
                assert_eq!(256 % tx, 0, "m {m} n4 {n4}");
                assert!(vec4s * 16 <= 16384, "m {m} n4 {n4}: tile {rows} x {tx}, {} bytes", vec4s * 16);
            }
        }
        assert_eq!(gemm_tile(100, 9), (16, 4));
        assert_eq!(gemm_tile(9, 64), (64, 2));
        assert_eq!(gemm_tile(361, 3), (4, 2));
    }

    /// `Tuning::block` forces one block on every 1x1 and dense layer, in the family's kernel,
    /// and leaves the tiled family and the depthwise layers alone.
    #[test]
    fn block_override() {
        let t = Tuning { block: Some((4, 8)), ..Tuning::default() };
        let forced = Rule::BlockOverride;
        assert_eq!(sel(SG, t.clone()).gemm(361, 40, true), (Variant::SubgroupBlocked { rm: 4, cn: 8 }, forced));
        let plain = sel(KernelProfile::RegisterBlocked, t.clone());
        assert_eq!(plain.dense(9, 4), (Variant::RegisterBlocked { rm: 4, cn: 8 }, forced));
        assert_eq!(sel(KernelProfile::Tiled, t.clone()).gemm(361, 40, true).0, Variant::Tiled);
        assert_eq!(sel(SG, t).depthwise_block(19).0, SG.depthwise_variant(19));
    }

    /// Packed 1x1 layers keep the narrow blocks; the others get the wide ones.
    #[test]
    fn pointwise_packing() {
        let f16 = Storage::F16;
        let sg = sel(SG, Tuning::default());
        let mut p = pointwise(361, 80, 480);
        assert_eq!(sg.pointwise(&mut p, f16, true), Rule::PackedMeasured);
        assert!(p.packed && p.variant == Variant::SubgroupBlocked { rm: 8, cn: 8 });
        // An early expand conv (few inputs, many outputs) stays vec4<f16>, with wide columns.
        let mut p = pointwise(5625, 24, 144);
        assert_eq!(sg.pointwise(&mut p, f16, true), Rule::WideColumns);
        assert!(!p.packed && p.variant == Variant::SubgroupBlocked { rm: 8, cn: 12 });
        let all = sel(SG, Tuning { f16_packed: Packing::All, ..Tuning::default() });
        assert_eq!(all.pointwise(&mut p, f16, true), Rule::PackedAll);
        assert!(p.packed);
        // Weights beyond f16's range, f32 storage, or packing off: never packed.
        for (s, st, ok) in [(&all, f16, false), (&all, Storage::F32, true)] {
            s.pointwise(&mut p, st, ok);
            assert!(!p.packed);
        }
        let off = sel(SG, Tuning { f16_packed: Packing::Off, ..Tuning::default() });
        off.pointwise(&mut p, f16, true);
        assert!(!p.packed);
    }

    #[test]
    fn depthwise_blocks_and_knobs() {
        let d = Tuning::default();
        let sg = sel(SG, d.clone());
        assert_eq!(sg.depthwise_block(19), (Variant::SubgroupBlocked { rm: 7, cn: 4 }, Rule::DepthwiseSubgroup));
        let knob = sel(SG, Tuning { dw_ry: Some(2), ..d.clone() });
        assert_eq!(knob.depthwise_block(19), (Variant::SubgroupBlocked { rm: 7, cn: 2 }, Rule::DepthwiseKnob));
        let off = sel(SG, Tuning { dw_subgroups: false, dw_rx: Some(4), ..d.clone() });
        assert_eq!(off.depthwise_block(19), (Variant::RegisterBlocked { rm: 4, cn: 1 }, Rule::DepthwiseKnob));
        let plain = sel(KernelProfile::RegisterBlocked, d);
        assert_eq!(plain.depthwise_block(19), (Variant::RegisterBlocked { rm: 8, cn: 1 }, Rule::DepthwisePlain));
        // A 7x7 depthwise has no unrolled subgroup kernel: the rule says it fell back.
        let mut dw = Depthwise {
            h: 19,
            w: 19,
            c: 16,
            ho: 19,
            wo: 19,
            ks: 7,
            stride: 1,
            pad_t: 3,
            pad_l: 3,
            act: Act::None,
            variant: Variant::Tiled,
            packed: false,
        };
        assert_eq!(sg.depthwise(&mut dw, Storage::F32), Rule::DepthwiseFallback);
        assert_eq!(dw.effective_variant(), Variant::Tiled);
        dw.ks = 3;
        dw.pad_t = 1;
        dw.pad_l = 1;
        assert_eq!(sg.depthwise(&mut dw, Storage::F16), Rule::DepthwisePacked);
        assert!(dw.packed);
    }

    #[test]
    fn fusion_and_pools() {
        assert!(sel(SG, Tuning::default()).fuses());
        assert!(!sel(SG, Tuning { fuse: false, ..Tuning::default() }).fuses());
        assert!(!sel(KernelProfile::RegisterBlocked, Tuning::default()).fuses());
        let (p, r) = sel(KernelProfile::Tiled, Tuning::default()).pool(100, 1280);
        assert!(p.subgroups && r == Rule::PoolSubgroup, "pools use the device's subgroups in every family");
        let (p, r) = sel(SG, Tuning { pool_subgroups: false, ..Tuning::default() }).pool(100, 1280);
        assert!(!p.subgroups && r == Rule::PoolWorkgroup);
        let (p, _) = Selector::new(SG, Tuning::default(), false).pool(100, 1280);
        assert!(!p.subgroups, "no subgroups on the device");
        // Large maps spread over pixel ranges in the tiled family only.
        assert_eq!(sel(KernelProfile::Tiled, Tuning::default()).pool(22500, 32).0.parts, 22);
        assert_eq!(sel(KernelProfile::Tiled, Tuning::default()).pool(100, 1280).0.parts, 1);
        assert_eq!(sel(KernelProfile::Tiled, Tuning::default()).pool(300 * 300 * 9, 4).0.parts, 64);
        assert_eq!(sel(SG, Tuning::default()).pool(22500, 32).0.parts, 1);
    }

    fn report(device_type: &str, subgroups: bool, sizes: (u32, u32)) -> crate::AdapterReport {
        crate::AdapterReport {
            name: "test".into(),
            backend: "Vulkan".into(),
            device_type: device_type.into(),
            driver: String::new(),
            f16: true,
            subgroups,
            timestamps: true,
            subgroup_sizes: sizes,
            others: Vec::new(),
        }
    }

    #[test]
    fn family_per_adapter() {
        let lavapipe = report("Cpu", true, (8, 8));
        assert_eq!(family(&lavapipe, None).0, SG);
        assert_eq!(family(&report("Cpu", true, (4, 4)), None).0, KernelProfile::RegisterBlocked);
        assert_eq!(family(&report("DiscreteGpu", true, (32, 32)), None).0, KernelProfile::Tiled);
        assert_eq!(family(&lavapipe, Some(KernelProfile::Tiled)).0, KernelProfile::Tiled);
        // The subgroup family only where subgroups are exactly 8 wide.
        assert_eq!(family(&report("DiscreteGpu", true, (32, 32)), Some(SG)).0, KernelProfile::Tiled);
    }
}
