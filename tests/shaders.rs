//! Every shader a plan can launch parses and validates with naga, for every storage it can run
//! with: the hand-written ones and every emitter key the kernels' selection produces
//! ([`all_shaders`]), and that list holds every (shader, storage) of the real plans. Shaders
//! are validated with no optional capability, except the subgroup kernels, which may use
//! subgroup operations (and are only selected where the adapter has them), the f16-storage
//! variants, which need `shader-f16`, and the packed-f16 kernels, whose
//! pack2x16float/unpack2x16float need naga's SHADER_FLOAT16_IN_FLOAT32; the binding tables
//! must match the host's.

mod common;

use gated_ssd::kernels::wgsl::{self, Emitted};
use gated_ssd::kernels::{
    all_shaders, Dtype, KernelProfile, Selector, Shader, ShaderFile, Storage, Tuning, HAND_WRITTEN,
};
use naga::valid::{Capabilities, ShaderStages, SubgroupOperationSet, ValidationFlags, Validator};

fn validate(shader: &Shader, source: &str, extra: Capabilities, what: &str) {
    let name = shader.name();
    let module = naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{name} ({what}): {}", e.emit_to_string(source)));
    let uses_subgroups = source.contains("subgroup");
    let mut caps = extra | if uses_subgroups { Capabilities::SUBGROUP } else { Capabilities::empty() };
    // The packed-f16 kernels' pack2x16float/unpack2x16float: naga gates them behind
    // SHADER_FLOAT16_IN_FLOAT32, which wgpu grants on Vulkan; those kernels are only selected
    // with f16 storage.
    if source.contains("pack2x16float") {
        caps |= Capabilities::SHADER_FLOAT16_IN_FLOAT32;
    }
    let mut v = Validator::new(ValidationFlags::all(), caps);
    if uses_subgroups {
        v.subgroup_stages(ShaderStages::COMPUTE).subgroup_operations(SubgroupOperationSet::all());
    }
    v.validate(&module).unwrap_or_else(|e| panic!("{name} ({what}): {e:?}"));
    let bindings = module.global_variables.iter().filter(|(_, v)| v.binding.is_some()).count();
    assert_eq!(bindings, shader.writable().len(), "{name} ({what}): binding table does not match the shader");
}

/// Every shader, in every storage it declares (f16 storage where it has the storage aliases).
#[test]
fn every_shader_validates() {
    let all = all_shaders();
    assert!(all.len() >= HAND_WRITTEN.len() + 15, "only {} shaders", all.len());
    for shader in &all {
        for storage in shader.storages() {
            let src = shader.source_for(storage).unwrap_or_else(|e| panic!("{e}"));
            let caps = if storage == Storage::F32 { Capabilities::empty() } else { Capabilities::SHADER_FLOAT16 };
            if storage.y == Dtype::F16 {
                assert!(src.contains("alias YS = f16;"), "{}: YS not rewritten", shader.name());
            }
            validate(shader, &src, caps, &format!("{storage:?}"));
        }
    }
}

/// The plans of every fixture network, kernel family, map storage and subgroup support launch
/// only shaders of [`all_shaders`], each with a storage it lists.
#[test]
fn all_shaders_covers_every_plan() {
    let all: Vec<(Shader, Vec<Storage>)> = all_shaders().into_iter().map(|s| (s, s.storages())).collect();
    let mut checked = 0;
    for config in ["efficientnet_b0", "efficientnet_lite0", "efficientnet_b0_c3w64"] {
        let wf = gated_ssd::weights::WeightFile::from_bytes(common::synth_weights(config), config).unwrap();
        for profile in [KernelProfile::Tiled, KernelProfile::RegisterBlocked, KernelProfile::RegisterBlockedSubgroup] {
            for maps in [Dtype::F32, Dtype::F16] {
                for subgroups in [false, true] {
                    let sel = Selector::new(profile, Tuning::default(), subgroups);
                    let graph = gated_ssd::model::build_for(&wf, &sel, maps).unwrap();
                    for op in &graph.ops {
                        let shader = op.kernel.shader();
                        let listed = all.iter().find(|(s, _)| s.key() == shader.key());
                        let (_, storages) =
                            listed.unwrap_or_else(|| panic!("{}: {} not listed", op.name, shader.name()));
                        assert!(storages.contains(&op.storage), "{}: {} in {:?}", op.name, shader.name(), op.storage);
                        checked += 1;
                    }
                }
            }
        }
    }
    assert!(checked > 1000, "only {checked} launches");
}

/// The probe shader of `examples/load_probe.rs` (not a kernel of the library; its
/// `unpack2x16float` needs naga's SHADER_FLOAT16_IN_FLOAT32, which wgpu grants on Vulkan).
#[test]
fn load_probe_validates() {
    static PROBE: ShaderFile = ShaderFile {
        name: "load_probe",
        text: include_str!("../examples/load_probe.wgsl"),
        writable: &[false, false, false, true],
    };
    let probe = Shader::File(&PROBE);
    validate(&probe, PROBE.text, Capabilities::SHADER_FLOAT16_IN_FLOAT32, "f32");
}

/// The bench's FMA peak probe (`src/cli/fma_peak.wgsl`; not a kernel of the library).
#[test]
fn fma_peak_validates() {
    static FMA_PEAK: ShaderFile =
        ShaderFile { name: "fma_peak", text: include_str!("../src/cli/fma_peak.wgsl"), writable: &[false, true] };
    validate(&Shader::File(&FMA_PEAK), FMA_PEAK.text, Capabilities::empty(), "f32");
}

/// Every kernel that moves activations has the storage aliases (and so is validated with f16
/// storage above); a shader without them refuses f16 storage instead of silently staying f32.
#[test]
fn activation_kernels_take_f16_storage() {
    let names: Vec<String> =
        all_shaders().iter().filter(|s| s.storages().contains(&Storage::F16)).map(|s| s.name().into_owned()).collect();
    for want in [
        "preprocess",
        "pointwise",
        "pointwise_rb",
        "pointwise_sg",
        "pointwise_sgh",
        "depthwise_sgh_k3s1",
        "depthwise",
        "depthwise_rb",
        "depthwise_sg_k5s2",
        "conv2d",
        "conv2d_rb",
        "conv2d_sg",
        "conv2d_sg_v4",
        "expand_dw_k5s2_i24",
        "pool_mean",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} has no storage aliases");
    }
    let linear = Shader::File(&gated_ssd::kernels::LINEAR);
    assert!(linear.source_for(Storage::F16).is_err());
}

/// Accumulator blocks `acc{row}_{column}` an emitted shader declares: (rows, columns).
fn accumulator_block(key: Emitted) -> (u32, u32) {
    let src = key.source();
    let (mut rows, mut cols) = (0, 0);
    for decl in src.split("var acc").skip(1) {
        let name: String = decl.chars().take_while(|c| c.is_ascii_digit() || *c == '_').collect();
        if let Some((r, c)) = name.split_once('_') {
            rows = rows.max(r.parse::<u32>().unwrap() + 1);
            cols = cols.max(c.parse::<u32>().unwrap() + 1);
        }
    }
    (rows, cols)
}

/// The blocks the host plans with fit the emitted kernels: the kernels declare the blocks of
/// the shared limits, and the selection's blocks for every layer size stay within them.
#[test]
fn host_blocks_fit_the_emitted_limits() {
    use gated_ssd::kernels::{subgroup_columns, DepthwiseProject, Variant};
    use wgsl::{DWP_MAX_CN, MAX_CN, MAX_CN_SG, MAX_RM, MAX_RX, MAX_RY};
    assert_eq!(accumulator_block(Emitted::DwProject { ks: 3, stride: 1 }), (32, DWP_MAX_CN));
    assert_eq!(DepthwiseProject::MAX_N4, DWP_MAX_CN);
    for key in [Emitted::PointwiseSg, Emitted::Conv2dSg { v4: false }, Emitted::Conv2dSg { v4: true }] {
        assert_eq!(accumulator_block(key), (MAX_RM, MAX_CN_SG), "{}", key.name());
    }
    for key in [Emitted::PointwiseRb, Emitted::Conv2dRb, Emitted::PointwiseSgh] {
        assert_eq!(accumulator_block(key), (MAX_RM, MAX_CN), "{}", key.name());
    }
    assert_eq!(accumulator_block(Emitted::DepthwiseSg { ks: 3, stride: 1, packed: false }), (MAX_RY, MAX_RX));
    assert_eq!((1..=4096).map(subgroup_columns).max(), Some(MAX_CN_SG));
    let profiles = [KernelProfile::RegisterBlocked, KernelProfile::RegisterBlockedSubgroup];
    for profile in profiles {
        for m in (1..=400).chain([1024, 4761, 22500]) {
            for n in (1..=2048).step_by(13) {
                for v in [profile.conv_variant(m, n), profile.pointwise_variant(m, n), profile.dense_variant(m, n)] {
                    let (rm, cn, most) = match v {
                        Variant::RegisterBlocked { rm, cn } => (rm, cn, MAX_CN),
                        Variant::SubgroupBlocked { rm, cn } => (rm, cn, MAX_CN_SG),
                        Variant::Tiled => panic!("{profile:?}: tiled"),
                    };
                    assert!([2, 4, 8].contains(&rm) && rm <= MAX_RM && (1..=most).contains(&cn), "{v:?} ({m}, {n})");
                }
            }
        }
        for wo in 1..=400 {
            match profile.depthwise_variant(wo) {
                Variant::RegisterBlocked { rm, .. } => assert!([4, 8].contains(&rm) && rm <= MAX_RX, "{wo}: {rm}"),
                Variant::SubgroupBlocked { rm, cn } => {
                    assert!((4..=MAX_RX).contains(&rm) && [1, 2, 4].contains(&cn) && cn <= MAX_RY, "{wo}: {rm} {cn}")
                }
                Variant::Tiled => panic!("{profile:?}: tiled depthwise"),
            }
        }
    }
}

/// The emitted 1x1 and dense kernels run rows 0 and 1 always and every later row behind
/// `RM > r` (RM is 2, 4 or 8). The kernel tests could not see a missing guard: a row past RM
/// recomputes and rewrites the next thread's pixel with the same value.
#[test]
fn gemm_rows_past_rm_are_guarded() {
    let keys = [
        Emitted::PointwiseRb,
        Emitted::PointwiseSg,
        Emitted::PointwiseSgh,
        Emitted::Conv2dRb,
        Emitted::Conv2dSg { v4: false },
        Emitted::Conv2dSg { v4: true },
    ];
    for key in keys {
        let src = key.source();
        let name = key.name();
        assert!(!src.contains("RM > 1u") && !src.contains("RM > 0u"), "{name}: rows 0 and 1 are guarded");
        for r in 2..wgsl::MAX_RM {
            assert!(src.contains(&format!("if (RM > {r}u)")), "{name}: no guard for row {r}");
        }
    }
}
