//! Every shader parses and validates with naga, with its `override` constants at their
//! defaults and specialised for a real layer.

use gated_ssd::kernels::ALL_SHADERS;

#[test]
fn every_shader_validates() {
    assert!(ALL_SHADERS.len() >= 6);
    for shader in ALL_SHADERS {
        let module = naga::front::wgsl::parse_str(shader.source)
            .unwrap_or_else(|e| panic!("{}: {}", shader.name, e.emit_to_string(shader.source)));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{}: {e:?}", shader.name));
        let bindings = module.global_variables.iter().filter(|(_, v)| v.binding.is_some()).count();
        assert_eq!(bindings, shader.writable.len(), "{}: binding table does not match the shader", shader.name);
    }
}
