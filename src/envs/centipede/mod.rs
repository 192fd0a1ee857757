//! NerveNet's Centipede (docs/sources.md §3): a generated model of N legs on N/2 torso segments, and its locomotion task.
//!
//! [`generator`] writes the MJCF for any even leg count (the committed `models/centipede_{four,six,ten}.xml` are
//! its output); [`env`] is the CentipedeN-v1 task on top of it.

pub mod env;
pub mod generator;

pub use env::{env_name, CentipedeConfig, CentipedeEnv};
pub use generator::{
    centipede_xml, committed_model_path, leg_count_name, write_centipede_xml, CentipedeShape,
    COMMITTED_MODELS,
};
