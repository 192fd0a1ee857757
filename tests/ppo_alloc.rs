//! A PPO iteration's allocations do not grow with the rollout length: collecting a step (policy forward,
//! sampling, environment step, normalisers, truncation values) and a minibatch update allocate nothing.
//!
//! Counted with dhat's heap-testing mode as this test binary's global allocator; a single #[test] so no other
//! test thread allocates during the measurement.

#[path = "suite/common/mod.rs"]
mod common;

use common::mlp_trainer;
use coordigraph::envs::EnvMaker;
use coordigraph::ppo::config::PpoConfig;

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

/// Heap blocks allocated by the second iteration of a one-thread trainer collecting `num_steps` per env.
fn blocks_in_one_iteration(env: &str, num_steps: usize) -> u64 {
    let config = PpoConfig {
        total_steps: 8 * 2 * num_steps as u64,
        num_envs: 2,
        num_steps,
        num_minibatches: 4,
        update_epochs: 2,
        ..PpoConfig::default()
    };
    let mut trainer = mlp_trainer(EnvMaker::new(env), config, 5, 1);
    trainer.iteration().unwrap();
    let before = dhat::HeapStats::get().total_blocks;
    trainer.iteration().unwrap();
    dhat::HeapStats::get().total_blocks - before
}

#[test]
fn iteration_allocations_do_not_grow_with_rollout_length() {
    let _profiler = dhat::Profiler::builder().testing().build();
    // Hopper ends episodes early (resets on the way); HalfCheetah's 1000-step time limit truncates both
    // environments inside the second iteration of 600 steps, so the final-observation values are exercised.
    for (env, short, long) in [("hopper", 64, 320), ("half_cheetah", 600, 1200)] {
        let (few, many) = (
            blocks_in_one_iteration(env, short),
            blocks_in_one_iteration(env, long),
        );
        let extra_steps = (2 * (long - short)) as u64;
        // Per-iteration buffers (metrics, the episode list growing by doubling) are allowed; one block per step
        // would add `extra_steps`.
        assert!(
            many <= few + extra_steps / 16,
            "{env}: {few} blocks at {short} steps per env, {many} at {long} ({extra_steps} more steps)"
        );
        eprintln!("{env}: {few} blocks at {short} steps, {many} at {long}");
    }
}
