//! Snapshots restore environments bit for bit: the basis of exactly resumable training.

use coordigraph::envs::{env_rng, EnvMaker, VecEnv};
use rand::Rng;

fn actions(rng: &mut coordigraph::envs::EnvRng, n: usize, low: &[f64], high: &[f64]) -> Vec<f64> {
    (0..n)
        .flat_map(|_| {
            low.iter()
                .zip(high)
                .map(|(&l, &h)| rng.random_range(l..=h))
                .collect::<Vec<_>>()
        })
        .collect()
}

/// Steps `rounds` times and records observations and rewards.
fn trace(envs: &mut VecEnv, rounds: usize, seed: u64) -> Vec<(Vec<f64>, Vec<f64>)> {
    let spec = envs.spec().clone();
    let mut rng = env_rng(seed, 99);
    (0..rounds)
        .map(|_| {
            let a = actions(&mut rng, envs.len(), &spec.action_low, &spec.action_high);
            let rewards = envs.step(&a).unwrap().iter().map(|t| t.reward).collect();
            (envs.observations().to_vec(), rewards)
        })
        .collect()
}

fn check_resume(name: &str) {
    let maker = EnvMaker::new(name);
    let mut original = VecEnv::new(&maker, 3, 11, 1).unwrap();
    trace(&mut original, 40, 1);
    let snapshot = original.snapshot();
    let expected = trace(&mut original, 60, 2);

    let mut resumed = VecEnv::new(&maker, 3, 12345, 2).unwrap();
    resumed.restore(&snapshot).unwrap();
    let got = trace(&mut resumed, 60, 2);
    assert_eq!(got, expected, "{name}: resumed trajectory differs");
}

#[test]
fn vec_env_snapshot_resumes_bit_for_bit_on_every_paper_env() {
    for name in coordigraph::envs::PAPER_ENVS {
        check_resume(name);
    }
}

#[test]
fn snapshot_of_another_env_is_rejected() {
    let hopper = VecEnv::new(&EnvMaker::new("hopper"), 2, 0, 1).unwrap();
    let mut walker = VecEnv::new(&EnvMaker::new("walker2d"), 2, 0, 1).unwrap();
    let error = walker.restore(&hopper.snapshot()).unwrap_err().to_string();
    assert!(
        error.contains("hopper") && error.contains("walker2d"),
        "{error}"
    );
    let mut three = VecEnv::new(&EnvMaker::new("hopper"), 3, 0, 1).unwrap();
    assert!(three
        .restore(&hopper.snapshot())
        .unwrap_err()
        .to_string()
        .contains("2 × hopper"));
}
