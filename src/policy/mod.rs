//! The policy layer: architectures behind one batched interface, and the Gaussian action head.

pub mod config;
