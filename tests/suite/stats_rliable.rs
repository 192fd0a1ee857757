//! The statistics of `table --stats` against Python's rliable (Agarwal et al., NeurIPS 2021) on a fixed small score
//! matrix: tests/fixtures/rliable/scores.json, made by scripts/bench/rliable-fixture.sh. The point estimates are
//! deterministic and match to 1e-9; rliable's bootstrap intervals come from numpy's random stream, so ours (from
//! another stream, the same resampling scheme) are only required to land close to them.

use std::collections::BTreeMap;

use coordigraph::report::stats::{
    iqm, mean_probability_of_improvement, median, performance_profile, pooled_iqm,
    probability_of_improvement, Bootstrap,
};
use serde::Deserialize;

#[derive(Deserialize)]
struct Pair {
    a: String,
    b: String,
    p: f64,
    task_p: Vec<f64>,
    ci: [f64; 2],
}

#[derive(Deserialize)]
struct Fixture {
    /// Algorithm → runs × tasks.
    scores: BTreeMap<String, Vec<Vec<f64>>>,
    taus: Vec<f64>,
    aggregate_iqm: BTreeMap<String, f64>,
    task_iqm: BTreeMap<String, Vec<f64>>,
    task_median: BTreeMap<String, Vec<f64>>,
    score_distribution: BTreeMap<String, Vec<f64>>,
    probability_of_improvement: Vec<Pair>,
    aggregate_iqm_ci: BTreeMap<String, [f64; 2]>,
    bootstrap_reps: usize,
}

fn fixture() -> Fixture {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/rliable/scores.json"
    );
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// Runs × tasks → one vector of runs per task (the strata of the bootstrap).
fn by_task(matrix: &[Vec<f64>]) -> Vec<Vec<f64>> {
    (0..matrix[0].len())
        .map(|t| matrix.iter().map(|run| run[t]).collect())
        .collect()
}

fn assert_close(ours: f64, theirs: f64, what: &str) {
    assert!(
        (ours - theirs).abs() <= 1e-9,
        "{what}: ours {ours}, rliable {theirs}"
    );
}

#[test]
fn point_estimates_match_rliable() {
    let fixture = fixture();
    assert_eq!(fixture.scores.len(), 3);
    for (name, matrix) in &fixture.scores {
        let tasks = by_task(matrix);
        assert_close(
            pooled_iqm(&tasks).unwrap(),
            fixture.aggregate_iqm[name],
            &format!("{name} aggregate IQM"),
        );
        for (t, runs) in tasks.iter().enumerate() {
            assert_close(
                iqm(runs).unwrap(),
                fixture.task_iqm[name][t],
                &format!("{name} task {t} IQM"),
            );
            assert_close(
                median(runs).unwrap(),
                fixture.task_median[name][t],
                &format!("{name} task {t} median"),
            );
        }
        let profile = performance_profile(&tasks.concat(), &fixture.taus);
        for ((ours, theirs), tau) in profile
            .iter()
            .zip(&fixture.score_distribution[name])
            .zip(&fixture.taus)
        {
            assert_close(*ours, *theirs, &format!("{name} profile at τ = {tau}"));
        }
    }
    assert_eq!(fixture.probability_of_improvement.len(), 4);
    for pair in &fixture.probability_of_improvement {
        let (x, y) = (
            by_task(&fixture.scores[&pair.a]),
            by_task(&fixture.scores[&pair.b]),
        );
        for (t, theirs) in pair.task_p.iter().enumerate() {
            assert_close(
                probability_of_improvement(&x[t], &y[t]).unwrap(),
                *theirs,
                &format!("P({} > {}) on task {t}", pair.a, pair.b),
            );
        }
        let interleaved: Vec<Vec<f64>> = x
            .iter()
            .zip(&y)
            .flat_map(|(a, b)| [a.clone(), b.clone()])
            .collect();
        assert_close(
            mean_probability_of_improvement(&interleaved).unwrap(),
            pair.p,
            &format!("P({} > {})", pair.a, pair.b),
        );
    }
}

/// Same scheme (runs resampled within each task, each algorithm on its own), same number of resamples, another
/// random stream: the interval ends agree to within a tenth of the interval's width.
#[test]
fn stratified_intervals_land_near_rliable() {
    let fixture = fixture();
    let bootstrap = Bootstrap::new(fixture.bootstrap_reps, 0).unwrap();
    let near = |ours: [f64; 2], theirs: [f64; 2], what: &str| {
        let slack = 0.1 * (theirs[1] - theirs[0]);
        assert!(
            (ours[0] - theirs[0]).abs() <= slack && (ours[1] - theirs[1]).abs() <= slack,
            "{what}: ours {ours:?}, rliable {theirs:?}"
        );
    };
    for (name, matrix) in &fixture.scores {
        let tasks = by_task(matrix);
        let groups: Vec<&[f64]> = tasks.iter().map(|t| t.as_slice()).collect();
        let ci = bootstrap.interval(&groups, name, |g| pooled_iqm(g).unwrap());
        near(
            [ci.low, ci.high],
            fixture.aggregate_iqm_ci[name],
            &format!("{name} aggregate IQM interval"),
        );
    }
    for pair in &fixture.probability_of_improvement {
        let (x, y) = (
            by_task(&fixture.scores[&pair.a]),
            by_task(&fixture.scores[&pair.b]),
        );
        let groups: Vec<&[f64]> = x
            .iter()
            .zip(&y)
            .flat_map(|(a, b)| [a.as_slice(), b.as_slice()])
            .collect();
        let ci = bootstrap.interval(&groups, &format!("{}>{}", pair.a, pair.b), |g| {
            mean_probability_of_improvement(g).unwrap()
        });
        near(
            [ci.low, ci.high],
            pair.ci,
            &format!("P({} > {}) interval", pair.a, pair.b),
        );
    }
}
