//! The policy layer: architectures behind one batched interface, and the Gaussian action head.

pub mod checkpoint;
pub mod config;
pub mod coordigraph;
pub mod error;
pub mod gaussian;
pub mod graph_common;
pub mod mlp;
pub mod nervenet;
pub mod spec;
pub mod traits;
mod type_log_std;

pub use checkpoint::{load_policy, load_policy_transfer, save_policy};
pub use config::{ActivationName, MlpPolicyConfig, PolicyConfig};
pub use coordigraph::{CoordigraphPolicy, CoordigraphWorkspace, COORDIGRAPH_KIND};
pub use error::{PolicyError, PolicyResult};
pub use gaussian::{DiagGaussian, LogStd};
pub use mlp::{MlpPolicy, MlpPolicyWorkspace};
pub use nervenet::{NervenetPolicy, NervenetWorkspace, NERVENET_KIND};
pub use spec::PolicySpec;
pub use traits::{OutputGrads, Policy, PolicyOutput};
