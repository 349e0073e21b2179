//! The GPU-driven gate (`shaders/gate_compact.wgsl`): compacts the frames whose person
//! probability is above the threshold and writes the indirect dispatch arguments of the
//! extras and heads, so a gated batch needs no round trip to the host.
//! Bindings: logits [N] (vec4), params (threshold bits, N), dims [launches] (x, y),
//! then written: frames [K], info (K, frames...), args [launches] (x, y, K).

#[derive(Debug, Clone, PartialEq)]
pub struct GateCompact {
    /// Number of extras/heads launches that get indirect arguments.
    pub launches: u32,
}
