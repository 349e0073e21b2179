//! Every shader parses and validates with naga. Shaders are validated with no optional
//! capability, except the subgroup kernel, which may use subgroup operations (and is only
//! selected where the adapter has them); the binding tables must match the host's.

use gated_ssd::kernels::ALL_SHADERS;
use naga::valid::{Capabilities, ShaderStages, SubgroupOperationSet, ValidationFlags, Validator};

#[test]
fn every_shader_validates() {
    assert!(ALL_SHADERS.len() >= 6);
    for shader in ALL_SHADERS {
        let module = naga::front::wgsl::parse_str(shader.source)
            .unwrap_or_else(|e| panic!("{}: {}", shader.name, e.emit_to_string(shader.source)));
        let uses_subgroups = shader.source.contains("subgroup");
        let caps = if uses_subgroups { Capabilities::SUBGROUP } else { Capabilities::empty() };
        let mut v = Validator::new(ValidationFlags::all(), caps);
        if uses_subgroups {
            v.subgroup_stages(ShaderStages::COMPUTE).subgroup_operations(SubgroupOperationSet::all());
        }
        v.validate(&module).unwrap_or_else(|e| panic!("{}: {e:?}", shader.name));
        let bindings = module.global_variables.iter().filter(|(_, v)| v.binding.is_some()).count();
        assert_eq!(bindings, shader.writable.len(), "{}: binding table does not match the shader", shader.name);
    }
}
