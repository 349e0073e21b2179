//! Every shader parses and validates with naga. Shaders are validated with no optional
//! capability, except the subgroup kernels, which may use subgroup operations (and are only
//! selected where the adapter has them), the f16-storage variants, which need `shader-f16`,
//! and the packed-f16 kernels, whose pack2x16float/unpack2x16float need naga's
//! SHADER_FLOAT16_IN_FLOAT32; the binding tables must match the host's.

use gated_ssd::kernels::{Dtype, Shader, Storage, ALL_SHADERS};
use naga::valid::{Capabilities, ShaderStages, SubgroupOperationSet, ValidationFlags, Validator};

fn validate(shader: &Shader, source: &str, extra: Capabilities, what: &str) {
    let module = naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{} ({what}): {}", shader.name, e.emit_to_string(source)));
    let uses_subgroups = source.contains("subgroup");
    let mut caps = extra | if uses_subgroups { Capabilities::SUBGROUP } else { Capabilities::empty() };
    // The packed-f16 kernel's pack2x16float/unpack2x16float: naga gates them behind
    // SHADER_FLOAT16_IN_FLOAT32, which wgpu grants on Vulkan; that kernel is only selected with
    // f16 storage.
    if source.contains("pack2x16float") {
        caps |= Capabilities::SHADER_FLOAT16_IN_FLOAT32;
    }
    let mut v = Validator::new(ValidationFlags::all(), caps);
    if uses_subgroups {
        v.subgroup_stages(ShaderStages::COMPUTE).subgroup_operations(SubgroupOperationSet::all());
    }
    v.validate(&module).unwrap_or_else(|e| panic!("{} ({what}): {e:?}", shader.name));
    let bindings = module.global_variables.iter().filter(|(_, v)| v.binding.is_some()).count();
    assert_eq!(bindings, shader.writable.len(), "{} ({what}): binding table does not match the shader", shader.name);
}

#[test]
fn every_shader_validates() {
    assert!(ALL_SHADERS.len() >= 13);
    for shader in ALL_SHADERS {
        validate(shader, shader.source, Capabilities::empty(), "f32");
    }
}

/// The probe shader of `examples/load_probe.rs` (not a kernel of the library; its
/// `unpack2x16float` needs naga's SHADER_FLOAT16_IN_FLOAT32, which wgpu grants on Vulkan).
#[test]
fn load_probe_validates() {
    let probe = Shader {
        name: "load_probe",
        source: include_str!("../examples/load_probe.wgsl"),
        writable: &[false, false, false, true],
    };
    validate(&probe, probe.source, Capabilities::SHADER_FLOAT16_IN_FLOAT32, "f32");
}

/// Every kernel that moves activations has the storage aliases, and each of its f16 variants
/// (f16 in and out; f16 in, f32 out as the heads and pooling use) validates.
#[test]
fn f16_storage_variants_validate() {
    let typed: Vec<&Shader> = ALL_SHADERS.iter().copied().filter(|s| s.source.contains("alias YS = f32;")).collect();
    let names: Vec<&str> = typed.iter().map(|s| s.name).collect();
    for want in [
        "preprocess",
        "pointwise",
        "pointwise_rb",
        "pointwise_sg",
        "pointwise_sgh",
        "depthwise_sgh_k3s1",
        "depthwise",
        "depthwise_rb",
        "conv2d",
        "conv2d_rb",
        "conv2d_sg",
        "pool_mean",
    ] {
        assert!(names.contains(&want), "{want} has no storage aliases");
    }
    for shader in typed {
        let variants: &[Storage] = if shader.name == "preprocess" {
            &[Storage { x: Dtype::F32, y: Dtype::F16 }]
        } else {
            &[Storage::F16, Storage { x: Dtype::F16, y: Dtype::F32 }]
        };
        for &st in variants {
            let src = shader.source_for(st).unwrap_or_else(|e| panic!("{e}"));
            assert!(src.contains("alias YS = f16;") || st.y == Dtype::F32, "{}: YS not rewritten", shader.name);
            validate(shader, &src, Capabilities::SHADER_FLOAT16, &format!("{st:?}"));
        }
    }
    // A shader without the aliases refuses f16 storage instead of silently staying f32.
    let linear = shader_named("linear");
    assert!(linear.source_for(Storage::F16).is_err());
}

/// The library's shader called `name`.
fn shader_named(name: &str) -> &'static Shader {
    ALL_SHADERS.iter().copied().find(|s| s.name == name).unwrap_or_else(|| panic!("no shader {name}"))
}

/// Accumulator blocks `acc{row}_{column}` a generated shader declares: (rows, columns).
fn accumulator_block(shader: &str) -> (u32, u32) {
    let src = shader_named(shader).source;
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

/// The block limits the host plans with are the ones `tools/shaders/gen_register_blocked.py`
/// wrote into the shaders (they are kept equal by hand on both sides): the fused depthwise +
/// projection kernel's column block, the subgroup 1x1 and dense kernels' 16 columns
/// (`subgroup_columns`) and their 8 rows, and the 8 x 8 of the other blocked kernels.
#[test]
fn host_block_limits_match_the_generated_shaders() {
    use gated_ssd::kernels::{subgroup_columns, DepthwiseProject};
    assert_eq!(accumulator_block("dw_project_k3s1"), (32, DepthwiseProject::MAX_N4));
    let widest = (1..=512).map(subgroup_columns).max().unwrap();
    for shader in ["pointwise_sg", "conv2d_sg", "conv2d_sg_v4"] {
        assert_eq!(accumulator_block(shader), (8, widest), "{shader}");
    }
    // The plain blocked kernels and the packed 1x1 kernel: 8 x 8 (`blocked`, `packable`).
    for shader in ["pointwise_rb", "conv2d_rb", "pointwise_sgh"] {
        assert_eq!(accumulator_block(shader), (8, 8), "{shader}");
    }
}

/// The generated 1x1 and dense kernels run rows 0 and 1 always and every later row behind
/// `RM > r` (RM is 2, 4 or 8). The kernel tests could not see a missing guard: a row past RM
/// recomputes and rewrites the next thread's pixel with the same value.
#[test]
fn gemm_rows_past_rm_are_guarded() {
    for shader in ["pointwise_rb", "pointwise_sg", "pointwise_sgh", "conv2d_rb", "conv2d_sg", "conv2d_sg_v4"] {
        let src = shader_named(shader).source;
        assert!(!src.contains("RM > 1u") && !src.contains("RM > 0u"), "{shader}: rows 0 and 1 are guarded");
        for r in 2..8 {
            assert!(src.contains(&format!("if (RM > {r}u)")), "{shader}: no guard for row {r}");
        }
    }
}

/// The Rust emitter writes every generated file of `shaders/` byte for byte, and every file
/// with the generator's header is one of its keys.
#[test]
fn emitter_matches_the_generated_files() {
    use gated_ssd::kernels::wgsl::Emitted;
    let mut keys = vec![
        Emitted::PointwiseRb,
        Emitted::PointwiseSg,
        Emitted::PointwiseSgh,
        Emitted::Conv2dRb,
        Emitted::Conv2dSg { v4: false },
        Emitted::Conv2dSg { v4: true },
        Emitted::DepthwiseRb,
        Emitted::DwProject { ks: 3, stride: 1 },
        Emitted::ExpandDw { ks: 3, stride: 2, k4: 4 },
        Emitted::ExpandDw { ks: 5, stride: 2, k4: 6 },
    ];
    for (ks, stride) in [(3, 1), (3, 2), (5, 1), (5, 2)] {
        for packed in [false, true] {
            keys.push(Emitted::DepthwiseSg { ks, stride, packed });
        }
    }
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut generated: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| std::fs::read_to_string(p).unwrap().starts_with("// GENERATED by"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    generated.sort();
    let mut names: Vec<String> = keys.iter().map(|k| k.name()).collect();
    names.sort();
    assert_eq!(names, generated, "emitter keys against the generated files");
    for key in keys {
        let want = std::fs::read_to_string(dir.join(format!("{}.wgsl", key.name()))).unwrap();
        let got = key.source();
        if got != want {
            let line = got.lines().zip(want.lines()).position(|(a, b)| a != b);
            let show = |s: &str, i: usize| s.lines().nth(i).unwrap_or("<end>").to_string();
            let i = line.unwrap_or(got.lines().count().min(want.lines().count()));
            panic!(
                "{}: differs at line {}:\n emitted: {}\n file:    {}",
                key.name(),
                i + 1,
                show(&got, i),
                show(&want, i)
            );
        }
    }
}
