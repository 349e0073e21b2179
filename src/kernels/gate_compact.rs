//! The GPU-driven gate (`shaders/gate_compact.wgsl`): compacts the frames whose person
//! probability is above the threshold and writes the indirect dispatch arguments of the
//! launches after it (extras and heads; with an early gate, features.6..8 and the gate), so a
//! gated batch needs no round trip to the host.
//! Bindings: logits [slots] (vec4), params (threshold bits, N, force flags), dims [launches]
//! (x, y), source (count, frame per slot), then written: frames [K], slots [K],
//! info (K, frames...), args [launches] (x, y, K).

#[derive(Debug, Clone, PartialEq)]
pub struct GateCompact {
    /// Number of launches that get indirect arguments.
    pub launches: u32,
}
