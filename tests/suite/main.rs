//! The integration tests, in one test binary: each module is one former `tests/NAME.rs` (its tests are
//! `NAME::…`, so `cargo test --test suite NAME::` runs what `cargo test --test NAME` did), and the helper modules
//! are shared by them. One binary links the library once instead of once per file, which was most of a clean
//! CI run's build time.
//!
//! A filter matches anywhere in a test's name: `cli::` also selects the `*_cli` modules and `graph::` also
//! `cli_graph`; `cargo test --test suite cli:: -- --skip _cli::` and `graph:: -- --skip cli_graph::` select one.
//!
//! Only tests that need a `#[global_allocator]` of their own live outside it, each in its own binary
//! (`tests/*_alloc.rs`, dhat's heap profiler, and `tests/vec_env.rs`, a counting allocator): a global
//! allocator is per binary, and their counts are of every thread's allocations, so no other test may run beside
//! them. A new test belongs here as a module, not as a new file in `tests/`, unless it needs such an allocator.
//!
//! The tests here run in parallel threads of one process: none may set environment variables, change the
//! working directory or install process-wide state for itself; a child process is the place for that.

// Helpers shared by the test modules (also used by the allocation tests through `#[path]`).
mod common;
mod nn_common;
mod sweep_common;
mod synthetic_graphs;

mod archive_cli;
mod bench_python_cli;
mod centipede_env;
mod centipede_generator;
mod cli;
mod cli_graph;
mod configs;
mod coordigraph_reference;
mod direction;
mod direction_cli;
mod direction_symmetry;
mod docs_figures;
mod docs_links;
mod env_behaviour;
mod experiment_scripts;
mod graph;
mod graph_observer;
mod graph_symmetry;
mod graph_train;
mod gym_parity;
mod models;
mod nn_fastmath;
mod nn_fastmath_bench;
mod nn_gradcheck;
mod nn_graph_ops;
mod nn_optim;
mod nn_params;
mod nn_subequivariant;
mod plot_cli;
mod policy_coordigraph;
mod policy_gaussian;
mod policy_mlp;
mod policy_nervenet;
mod ppo_loss;
mod ppo_train;
mod readme_tables;
mod regress;
mod render;
mod reproduce_cli;
mod sim;
mod snapshot;
mod stats_rliable;
mod sweep_cli;
mod sweep_slurm;
mod table;
mod train_cli;
mod transfer_cli;
