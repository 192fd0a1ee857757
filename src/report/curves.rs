//! Learning curves from run directories: evaluation return against environment steps (`eval_return_mean` in
//! `metrics.csv`, ending with the final evaluation from `summary.json` when the run finished), or any other
//! column of `metrics.csv` (a training diagnostic such as `approx_kl`), grouped by agent and model (and variant,
//! see [`super::table::variant_labels`]), with the mean and a band over seeds.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use super::paper::{env_rank, model_rank};
use super::stats::mean_std;
use super::table::{read_config_json, variant_name};
use crate::policy::config::PolicyConfig;
use crate::run::metrics::{keys, read_metrics_csv, METRICS_CSV};
use crate::run::run_dir::CONFIG_JSON;
use crate::run::train::{load_summary, SUMMARY_JSON};

/// One run's curve.
#[derive(Debug, Clone, PartialEq)]
pub struct RunCurve {
    pub dir: PathBuf,
    pub env: String,
    pub policy: String,
    pub seed: u64,
    /// The run's variant label (`subequivariant=false`), empty when curves are not split by config keys.
    pub variant: String,
    /// (environment steps, the metric's value), by step.
    pub points: Vec<(u64, f64)>,
}

/// Reads a run's curve of `metric`, a column of its `metrics.csv`. For [`keys::EVAL_RETURN_MEAN`] a finished
/// run's last point is its final evaluation (the table's number); other metrics are drawn at every iteration that
/// logged a finite value.
pub fn load_curve(dir: &Path, metric: &str) -> anyhow::Result<RunCurve> {
    let identity = RunIdentity::read(dir)?;
    let rows = read_metrics_csv(dir.join(METRICS_CSV))?;
    if !rows.iter().any(|row| row.keys().any(|key| key == metric)) {
        let mut columns: Vec<&str> = rows.iter().flat_map(|row| row.keys()).collect();
        columns.sort_unstable();
        columns.dedup();
        bail!(
            "--metric {metric}: {} has no such column (it has: {})",
            dir.join(METRICS_CSV).display(),
            columns.join(", ")
        );
    }
    let mut points: Vec<(u64, f64)> = rows
        .iter()
        .filter_map(|row| Some((row.global_step, row.get(metric)?)))
        .filter(|(_, value)| value.is_finite())
        .collect();
    if metric == keys::EVAL_RETURN_MEAN && dir.join(SUMMARY_JSON).is_file() {
        let summary = load_summary(dir)?;
        points.retain(|(step, _)| *step < summary.global_step);
        points.push((summary.global_step, summary.final_return_mean));
    }
    if points.is_empty() {
        bail!(
            "{} has no {metric} value yet (none in {METRICS_CSV}{})",
            dir.display(),
            if metric == keys::EVAL_RETURN_MEAN {
                format!(" and no {SUMMARY_JSON}")
            } else {
                String::new()
            }
        );
    }
    Ok(RunCurve {
        dir: dir.to_path_buf(),
        env: identity.env,
        policy: identity.policy,
        seed: identity.seed,
        variant: String::new(),
        points,
    })
}

/// What a curve is grouped by, read from a run's `config.json` as plain JSON: a record keeps the config it was
/// trained with, which today's build may refuse to train (an earlier `matrix_embedding: 8`, say), and drawing its
/// curve needs only its agent, model and seed.
struct RunIdentity {
    env: String,
    policy: String,
    seed: u64,
}

impl RunIdentity {
    fn read(dir: &Path) -> anyhow::Result<RunIdentity> {
        let path = dir.join(CONFIG_JSON);
        let config = read_config_json(dir)
            .with_context(|| format!("{} is not a run directory", dir.display()))?;
        let field = |pointer: &str| {
            config
                .pointer(pointer)
                .with_context(|| format!("{} has no {pointer}", path.display()))
        };
        let text_of = |pointer: &str| -> anyhow::Result<String> {
            field(pointer)?
                .as_str()
                .map(str::to_string)
                .with_context(|| format!("{}: {pointer} is not a string", path.display()))
        };
        let policy = text_of("/policy/kind")?;
        if !PolicyConfig::KINDS.contains(&policy.as_str()) {
            bail!(
                "{}: /policy/kind is {policy:?}, not one of {:?}",
                path.display(),
                PolicyConfig::KINDS
            );
        }
        Ok(RunIdentity {
            env: text_of("/env/name")?,
            policy,
            seed: field("/run/seed")?.as_u64().with_context(|| {
                format!(
                    "{}: /run/seed is not a non-negative integer",
                    path.display()
                )
            })?,
        })
    }
}

/// What the band around the mean shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BandKind {
    /// From the lowest to the highest seed.
    MinMax,
    /// Mean ± one (population) standard deviation over seeds.
    Std,
}

/// A model's curve over seeds on one agent, at the steps every seed evaluated.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    pub policy: String,
    pub variant: String,
    pub seeds: Vec<u64>,
    pub steps: Vec<u64>,
    pub mean: Vec<f64>,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

/// The bands of one agent, models in the paper's order.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    pub env: String,
    pub bands: Vec<Band>,
}

/// Panels for `curves`, agents in the paper's column order; fails when two runs share (agent, model, variant,
/// seed) or the seeds of a group share no evaluation step.
pub fn panels(curves: &[RunCurve], kind: BandKind) -> anyhow::Result<Vec<Panel>> {
    let mut groups: BTreeMap<(&str, &str, &str), Vec<&RunCurve>> = BTreeMap::new();
    for curve in curves {
        let group = groups
            .entry((&curve.env, &curve.policy, &curve.variant))
            .or_default();
        if let Some(twin) = group.iter().find(|c| c.seed == curve.seed) {
            bail!(
                "two {} runs on {} with seed {}: {} and {} (a curve takes one run per seed; name the config \
                 keys they differ in with --variant)",
                variant_name(&curve.policy, &curve.variant),
                curve.env,
                curve.seed,
                twin.dir.display(),
                curve.dir.display()
            );
        }
        group.push(curve);
    }
    let mut panels: BTreeMap<&str, Vec<Band>> = BTreeMap::new();
    for ((env, _, _), group) in groups {
        panels.entry(env).or_default().push(band(&group, kind)?);
    }
    let mut panels: Vec<Panel> = panels
        .into_iter()
        .map(|(env, mut bands)| {
            bands.sort_by(|a, b| {
                (model_rank(&a.policy), &a.variant).cmp(&(model_rank(&b.policy), &b.variant))
            });
            Panel {
                env: env.to_string(),
                bands,
            }
        })
        .collect();
    panels.sort_by(|a, b| env_rank(&a.env).cmp(&env_rank(&b.env)));
    Ok(panels)
}

/// The band of one group: runs of one agent, model and variant.
fn band(group: &[&RunCurve], kind: BandKind) -> anyhow::Result<Band> {
    let (policy, variant) = (&group[0].policy, &group[0].variant);
    let lookups: Vec<BTreeMap<u64, f64>> = group
        .iter()
        .map(|c| c.points.iter().copied().collect())
        .collect();
    let steps: Vec<u64> = lookups[0]
        .keys()
        .copied()
        .filter(|step| lookups.iter().all(|l| l.contains_key(step)))
        .collect();
    if steps.is_empty() {
        let dirs: Vec<String> = group.iter().map(|c| c.dir.display().to_string()).collect();
        bail!(
            "the {} runs on {} share no logged step (different eval_every or num_envs × num_steps?): {}",
            variant_name(policy, variant),
            group[0].env,
            dirs.join(", ")
        );
    }
    let mut out = Band {
        policy: policy.clone(),
        variant: variant.clone(),
        seeds: group.iter().map(|c| c.seed).collect(),
        steps: steps.clone(),
        mean: Vec::new(),
        low: Vec::new(),
        high: Vec::new(),
    };
    out.seeds.sort_unstable();
    for step in steps {
        let values: Vec<f64> = lookups.iter().map(|l| l[&step]).collect();
        let (mean, std) = mean_std(&values).expect("a group has a run");
        let (low, high) = match kind {
            BandKind::MinMax => (
                values.iter().copied().fold(f64::INFINITY, f64::min),
                values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            ),
            BandKind::Std => (mean - std, mean + std),
        };
        out.mean.push(mean);
        out.low.push(low);
        out.high.push(high);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(env: &str, policy: &str, seed: u64, points: &[(u64, f64)]) -> RunCurve {
        RunCurve {
            dir: format!("runs/{env}-{policy}-{seed}").into(),
            env: env.into(),
            policy: policy.into(),
            seed,
            variant: String::new(),
            points: points.to_vec(),
        }
    }

    #[test]
    fn bands_cover_the_seeds_at_their_shared_steps() {
        let curves = [
            curve("hopper", "mlp", 0, &[(10, 1.0), (20, 3.0), (30, 5.0)]),
            curve("hopper", "mlp", 1, &[(10, 3.0), (20, 7.0)]),
            curve("hopper", "coordigraph", 0, &[(10, 2.0)]),
            curve("centipede_four", "mlp", 0, &[(5, 9.0)]),
        ];
        let found = panels(&curves, BandKind::MinMax).unwrap();
        assert_eq!(found[0].env, "centipede_four");
        let hopper = &found[1];
        assert_eq!(hopper.bands[0].policy, "coordigraph");
        let mlp = &hopper.bands[1];
        assert_eq!(mlp.steps, [10, 20], "only steps every seed has");
        assert_eq!(mlp.mean, [2.0, 5.0]);
        assert_eq!(
            (mlp.low.clone(), mlp.high.clone()),
            (vec![1.0, 3.0], vec![3.0, 7.0])
        );
        let std = panels(&curves, BandKind::Std).unwrap();
        assert_eq!(std[1].bands[1].low, [1.0, 3.0]);
        assert_eq!(std[1].bands[1].high, [3.0, 7.0]);
    }

    #[test]
    fn variants_of_a_model_get_bands_of_their_own() {
        let with = |variant: &str, seed, value| RunCurve {
            variant: variant.into(),
            ..curve("hopper", "coordigraph", seed, &[(10, value)])
        };
        let curves = [
            with("subequivariant=true", 0, 1.0),
            with("subequivariant=false", 0, 5.0),
            with("subequivariant=true", 1, 3.0),
            curve("hopper", "mlp", 0, &[(10, 7.0)]),
        ];
        let found = panels(&curves, BandKind::MinMax).unwrap();
        let bands: Vec<(&str, &str, &[f64])> = found[0]
            .bands
            .iter()
            .map(|b| (b.policy.as_str(), b.variant.as_str(), b.mean.as_slice()))
            .collect();
        assert_eq!(
            bands,
            [
                ("coordigraph", "subequivariant=false", &[5.0][..]),
                ("coordigraph", "subequivariant=true", &[2.0][..]),
                ("mlp", "", &[7.0][..]),
            ]
        );
    }

    #[test]
    fn unalignable_or_duplicate_runs_are_named() {
        let apart = [
            curve("hopper", "mlp", 0, &[(10, 1.0)]),
            curve("hopper", "mlp", 1, &[(20, 1.0)]),
        ];
        let error = panels(&apart, BandKind::MinMax).unwrap_err().to_string();
        assert!(
            error.contains("share no logged step") && error.contains("runs/hopper-mlp-1"),
            "{error}"
        );
        let twins = [
            curve("hopper", "mlp", 0, &[(10, 1.0)]),
            curve("hopper", "mlp", 0, &[(10, 1.0)]),
        ];
        let error = panels(&twins, BandKind::MinMax).unwrap_err().to_string();
        assert!(
            error.contains("two mlp runs on hopper with seed 0"),
            "{error}"
        );
    }
}
