//! Proximal policy optimisation over the vectorised environments.

pub mod config;
