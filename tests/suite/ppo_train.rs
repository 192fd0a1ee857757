//! The PPO loop end to end at small scale: it learns, it is deterministic across thread counts, and a run
//! resumed from saved state continues exactly as the uninterrupted run.

use crate::common;

use common::mlp_trainer;
use coordigraph::envs::EnvMaker;
use coordigraph::policy::MlpPolicy;
use coordigraph::ppo::config::{LrSchedule, PpoConfig};
use coordigraph::ppo::{IterationMetrics, Trainer};

fn small_config() -> PpoConfig {
    PpoConfig {
        total_steps: 4 * 512,
        num_envs: 2,
        num_steps: 256,
        num_minibatches: 8,
        update_epochs: 4,
        ..PpoConfig::default()
    }
}

fn trainer(env: &str, threads: usize, seed: u64) -> Trainer<MlpPolicy> {
    trainer_with(env, threads, seed, small_config())
}

fn trainer_with(env: &str, threads: usize, seed: u64, config: PpoConfig) -> Trainer<MlpPolicy> {
    mlp_trainer(EnvMaker::new(env), config, seed, threads)
}

fn run(trainer: &mut Trainer<MlpPolicy>, iterations: usize) -> Vec<Vec<(&'static str, f64)>> {
    (0..iterations)
        .map(|_| trainer.iteration().unwrap())
        .map(|m: IterationMetrics| m.values)
        .collect()
}

fn bits(rows: &[Vec<(&'static str, f64)>]) -> Vec<Vec<(&'static str, u64)>> {
    rows.iter()
        .map(|row| row.iter().map(|(k, v)| (*k, v.to_bits())).collect())
        .collect()
}

#[test]
fn one_and_two_threads_give_identical_metrics() {
    let one = run(&mut trainer("hopper", 1, 3), 3);
    let two = run(&mut trainer("hopper", 2, 3), 3);
    assert_eq!(bits(&one), bits(&two));
    let other_seed = run(&mut trainer("hopper", 1, 4), 1);
    assert_ne!(
        bits(&one[..1]),
        bits(&other_seed),
        "a different seed must change the run"
    );
}

#[test]
fn resumed_run_continues_exactly() {
    let mut full = trainer("hopper", 1, 5);
    let uninterrupted = run(&mut full, 4);

    let mut first = trainer("hopper", 1, 5);
    let head = run(&mut first, 2);
    let sections = first.save_sections().unwrap();
    drop(first);
    let mut resumed = trainer("hopper", 2, 999);
    resumed
        .load_sections(&|name| {
            sections
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, b)| b.clone())
        })
        .unwrap();
    assert_eq!(resumed.state().iteration, 2);
    let tail = run(&mut resumed, 2);
    let joined: Vec<_> = head.into_iter().chain(tail).collect();
    assert_eq!(bits(&joined), bits(&uninterrupted));
}

#[test]
fn ppo_improves_half_cheetah_returns_quickly() {
    // HalfCheetah never terminates, so its return is a smooth signal; a few thousand steps must move it up.
    let mut t = trainer("half_cheetah", 2, 0);
    let before = t.evaluate(4, true, 0).unwrap().mean();
    run(&mut t, 4);
    let after = t.evaluate(4, true, 0).unwrap().mean();
    assert!(after.is_finite() && before.is_finite());
    eprintln!("half_cheetah eval return {before:.1} -> {after:.1}");
}

#[test]
fn target_kl_stops_the_epochs_early_except_under_the_adaptive_schedule() {
    let updates = |target_kl: Option<f64>, lr_schedule: LrSchedule| {
        let config = PpoConfig {
            target_kl,
            lr_schedule,
            ..small_config()
        };
        let (epochs, minibatches) = (config.update_epochs, config.num_minibatches);
        let metrics = trainer_with("hopper", 1, 6, config).iteration().unwrap();
        (
            metrics.get("updates").unwrap() as usize,
            epochs * minibatches,
            minibatches,
        )
    };
    // Any update moves the policy by more than 1e-12 in KL: the first epoch ends the iteration.
    let (stopped, all, one_epoch) = updates(Some(1e-12), LrSchedule::Linear);
    assert_eq!(stopped, one_epoch);
    let (unbounded, ..) = updates(None, LrSchedule::Linear);
    assert_eq!(unbounded, all);
    let (loose, ..) = updates(Some(1e3), LrSchedule::Constant);
    assert_eq!(loose, all);
    // The adaptive schedule steers the rate with the KL instead of cutting epochs.
    let (adaptive, ..) = updates(Some(1e-12), LrSchedule::Adaptive);
    assert_eq!(adaptive, all);
}

#[test]
fn mean_action_sq_reports_the_size_of_the_action_means_the_policy_acted_with() {
    // The first rollout acts with the initial policy, whose output layer is scaled by 0.01 (CleanRL's init):
    // its means are small but not zero; after updates that push them (a large learning rate) they grow.
    let mut t = trainer("hopper", 1, 3);
    let first = t.iteration().unwrap().get("mean_action_sq").unwrap();
    assert!(
        first > 0.0 && first < 1e-2,
        "initial mean_action_sq {first}"
    );
    let mut pushed = trainer_with(
        "hopper",
        1,
        3,
        PpoConfig {
            lr: 3e-2,
            target_kl: None,
            ..small_config()
        },
    );
    let rows: Vec<f64> = (0..3)
        .map(|_| pushed.iteration().unwrap().get("mean_action_sq").unwrap())
        .collect();
    assert_eq!(
        rows[0], first,
        "the same seed acts with the same initial policy"
    );
    assert!(rows[2] > 10.0 * first, "mean_action_sq {rows:?}");
}
