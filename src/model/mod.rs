//! The network as a list of kernel launches over named tensors, built from a weights file:
//! the graph's types (`graph.rs`), the builder that checks shapes, folds BatchNorm and asks the
//! kernel selection for each launch (`build.rs`), the weight layouts (`layout.rs`) and the
//! file's metadata (`meta.rs`). The plan (`plan.rs`) turns a graph into GPU buffers and bind
//! groups.

mod build;
mod graph;
mod layout;
mod meta;

pub use build::{build, build_for, build_graph, build_stored};
pub use graph::{Bind, FrameSet, Graph, Io, Op, Stage, TensorDesc, WeightRange, GATE_STRIDE};
pub use layout::{depthwise_layout, gemm_layout, linear_layout};
pub use meta::ModelInfo;
