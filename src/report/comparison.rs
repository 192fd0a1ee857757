//! The statistics of a results table (`table --stats`, `plot --profile`; docs/statistics.md): for each (agent,
//! model) cell the run count, mean, sample std, median and interquartile mean (IQM) with its bootstrap interval;
//! across agents, scores normalised by the paper's traditional-graph mean on each agent and each model's
//! aggregate IQM with a stratified bootstrap interval; and the probability of improvement P(A > B) for every pair
//! of models, per agent and averaged over agents. After Agarwal et al., "Deep Reinforcement Learning at the Edge
//! of the Statistical Precipice" (NeurIPS 2021) and their `rliable` library.

use std::collections::BTreeMap;
use std::fmt::Write;

use anyhow::bail;
use serde::Serialize;

use super::paper::{model_name, paper_mean};
use super::stats::{
    iqm, mean, mean_probability_of_improvement, median, performance_profile, pooled_iqm,
    probability_of_improvement, sample_std, Bootstrap, Interval, CONFIDENCE,
};
use super::table::{grid, variant_name, MetricRows};
use crate::run::train::RunSummary;

/// Fewest runs in a cell for a spread, an interval or a comparison.
pub const MIN_RUNS: usize = 2;

/// Fewest runs in a cell for its bootstrap intervals to be read at face value: a resample of n runs is one of
/// C(2n−1, n) multisets (3 for n = 2, 10 for 3, 35 for 4), so with fewer the percentile interval understates the
/// uncertainty, and can be a single point. The paper reports five runs a cell.
pub const FEW_RUNS: usize = 5;

/// The distinct bootstrap resamples of n runs: the multisets of size n drawn from n, C(2n−1, n).
fn resample_multisets(n: usize) -> u64 {
    // C(2n−1, n) = ∏_{i=1..n} (n−1+i)/i; each partial product is itself a binomial coefficient, so exact.
    (1..=n as u64).fold(1, |c, i| c * (n as u64 - 1 + i) / i)
}

/// The normalising model: every agent's scores are divided by the paper's mean for this policy kind.
pub const NORMALISER_POLICY: &str = "nervenet";

/// What the normalised scores are, for the output.
pub const NORMALISATION: &str =
    "each run's score divided by the paper's Table 2 traditional-graph (NerveNet) mean on its agent";

/// The paper's traditional-graph mean on `env`, by which its scores are normalised (`None` off Table 2).
pub fn normaliser(env: &str) -> Option<f64> {
    paper_mean(NORMALISER_POLICY, env)
}

/// One model's runs, by agent in the table's column order (agents it has no runs on left out).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelRuns {
    /// The policy kind (`coordigraph`), for colours.
    pub policy: String,
    /// The name as the table prints it: `CoordiGraph`, `CoordiGraph (subequivariant=false)`.
    pub name: String,
    /// (agent, final returns by seed).
    pub by_env: Vec<(String, Vec<f64>)>,
}

impl ModelRuns {
    pub fn runs_on(&self, env: &str) -> Option<&[f64]> {
        self.by_env
            .iter()
            .find(|(e, _)| e == env)
            .map(|(_, r)| r.as_slice())
    }
}

/// The runs of `summaries` (`summaries[i]` labelled `variants[i]`) by model in the table's row order, and the
/// agents in its column order. Fails as the table does on two runs in one slot, and on a non-finite score.
pub fn model_runs(
    summaries: &[RunSummary],
    variants: &[String],
) -> anyhow::Result<(Vec<String>, Vec<ModelRuns>)> {
    if summaries.len() != variants.len() {
        bail!(
            "{} runs but {} variant labels",
            summaries.len(),
            variants.len()
        );
    }
    if let Some(bad) = summaries.iter().find(|s| !s.final_return_mean.is_finite()) {
        bail!(
            "{}: its final return is {}; the statistics need finite scores",
            bad.run_dir.display(),
            bad.final_return_mean
        );
    }
    let grid = grid(summaries, variants, false, false, &MetricRows::default())?;
    let models = grid
        .models
        .iter()
        .map(|((policy, variant), cells)| ModelRuns {
            policy: policy.clone(),
            name: variant_name(model_name(policy), variant),
            by_env: grid
                .envs
                .iter()
                .filter_map(|env| {
                    let cell = cells.get(env).filter(|c| !c.seeds.is_empty())?;
                    Some((env.clone(), cell.seeds.iter().map(|(_, r)| *r).collect()))
                })
                .collect(),
        })
        .filter(|m| !m.by_env.is_empty())
        .collect();
    Ok((grid.envs, models))
}

/// A model's normalised scores across agents, as the aggregate statistics use them.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalisedRuns {
    pub policy: String,
    pub name: String,
    /// The agents pooled, with each one's normalised scores (one group of the stratified bootstrap each).
    pub by_env: Vec<(String, Vec<f64>)>,
}

impl NormalisedRuns {
    pub fn groups(&self) -> Vec<&[f64]> {
        self.by_env.iter().map(|(_, r)| r.as_slice()).collect()
    }

    pub fn pooled(&self) -> Vec<f64> {
        self.by_env
            .iter()
            .flat_map(|(_, r)| r.iter().copied())
            .collect()
    }

    pub fn runs(&self) -> usize {
        self.by_env.iter().map(|(_, r)| r.len()).sum()
    }
}

/// Each model's scores on the agents with a paper traditional-graph mean and at least [`MIN_RUNS`] runs,
/// divided by that mean; models with no such agent are left out. The notes say what was left out.
pub fn normalised_runs(models: &[ModelRuns]) -> (Vec<NormalisedRuns>, Vec<String>) {
    let mut notes = Vec::new();
    let mut unnormalisable: Vec<&str> = Vec::new();
    let mut normalised = Vec::new();
    for model in models {
        let mut by_env = Vec::new();
        for (env, runs) in &model.by_env {
            let Some(divisor) = normaliser(env) else {
                if !unnormalisable.contains(&env.as_str()) {
                    unnormalisable.push(env);
                }
                continue;
            };
            if runs.len() < MIN_RUNS {
                notes.push(format!(
                    "{} on {env}: {} run, left out of the aggregate across agents (at least {MIN_RUNS} needed)",
                    model.name,
                    runs.len()
                ));
                continue;
            }
            by_env.push((env.clone(), runs.iter().map(|r| r / divisor).collect()));
        }
        if by_env.is_empty() {
            notes.push(format!(
                "{}: no agent with a paper traditional-graph mean and at least {MIN_RUNS} runs, so no aggregate \
                 across agents",
                model.name
            ));
        } else {
            normalised.push(NormalisedRuns {
                policy: model.policy.clone(),
                name: model.name.clone(),
                by_env,
            });
        }
    }
    if !unnormalisable.is_empty() {
        notes.insert(
            0,
            format!(
                "{} not in the paper's Table 2 (no traditional-graph mean to normalise by): left out of the \
                 aggregate IQM and the performance profiles, kept in the per-agent statistics and in P(A > B)",
                unnormalisable.join(", ")
            ),
        );
    }
    (normalised, notes)
}

/// A model's aggregate IQM of normalised scores and its stratified bootstrap interval (runs resampled within
/// each agent). The same numbers in `table --stats` and `plot --profile`.
pub fn aggregate_iqm(model: &NormalisedRuns, bootstrap: &Bootstrap) -> (f64, Interval) {
    let groups = model.groups();
    let point = iqm(&model.pooled()).unwrap_or(f64::NAN);
    let ci = bootstrap.interval(&groups, &format!("iqm/all/{}", model.name), |g| {
        pooled_iqm(g).unwrap_or(f64::NAN)
    });
    (point, ci)
}

/// The statistics of one (agent, model) cell, or of a model's normalised runs across agents (`env` "all").
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellStats {
    pub env: String,
    pub model: String,
    pub n: usize,
    /// Whether the numbers are of normalised scores (the aggregate across agents) rather than returns.
    pub normalised: bool,
    /// The agents pooled (the aggregate only).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub envs: Vec<String>,
    pub mean: f64,
    /// Sample standard deviation (n − 1); `None` below [`MIN_RUNS`] runs.
    pub std: Option<f64>,
    pub median: f64,
    pub iqm: f64,
    /// The IQM's 95% percentile bootstrap interval [low, high]; `None` below [`MIN_RUNS`] runs.
    pub iqm_ci: Option<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// P(A > B) on one agent, or averaged over agents (`env` "all").
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Improvement {
    pub a: String,
    pub b: String,
    pub env: String,
    pub p: f64,
    pub ci: [f64; 2],
    /// The agents averaged over (the average only).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub envs: Vec<String>,
}

/// How the intervals were made.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BootstrapInfo {
    pub method: &'static str,
    pub confidence: f64,
    pub resamples: usize,
    pub seed: u64,
}

/// What the aggregate's scores are divided by.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Normalisation {
    pub by: &'static str,
    /// The divisor per agent pooled by some model.
    pub means: BTreeMap<String, f64>,
}

/// Everything `table --stats` adds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StatsReport {
    pub bootstrap: BootstrapInfo,
    pub normalisation: Normalisation,
    /// Per (agent, model) in the table's order, then each model's aggregate (`env` "all").
    pub stats: Vec<CellStats>,
    pub improvement: Vec<Improvement>,
    pub notes: Vec<String>,
}

fn pair(ci: Interval) -> [f64; 2] {
    [ci.low, ci.high]
}

/// The statistics of `summaries` (`summaries[i]` labelled `variants[i]`, as [`super::table::render_variants`]).
pub fn stats_report(
    summaries: &[RunSummary],
    variants: &[String],
    bootstrap: &Bootstrap,
) -> anyhow::Result<StatsReport> {
    let (envs, models) = model_runs(summaries, variants)?;
    let mut notes = Vec::new();
    let mut stats = Vec::new();
    for env in &envs {
        for model in &models {
            let Some(runs) = model.runs_on(env) else {
                continue;
            };
            let enough = runs.len() >= MIN_RUNS;
            let iqm_ci = enough.then(|| {
                pair(
                    bootstrap.interval(&[runs], &format!("iqm/{env}/{}", model.name), |g| {
                        iqm(&g[0]).unwrap_or(f64::NAN)
                    }),
                )
            });
            let note = (!enough).then(|| {
                format!(
                    "{} run: no std, interval or comparison (at least {MIN_RUNS} runs needed)",
                    runs.len()
                )
            });
            stats.push(CellStats {
                env: env.clone(),
                model: model.name.clone(),
                n: runs.len(),
                normalised: false,
                envs: Vec::new(),
                mean: mean(runs).unwrap_or(f64::NAN),
                std: sample_std(runs),
                median: median(runs).unwrap_or(f64::NAN),
                iqm: iqm(runs).unwrap_or(f64::NAN),
                iqm_ci,
                note,
            });
        }
    }

    let few: Vec<String> = stats
        .iter()
        .filter(|c| (MIN_RUNS..FEW_RUNS).contains(&c.n))
        .map(|c| format!("{} on {} ({})", c.model, c.env, c.n))
        .collect();
    if !few.is_empty() {
        let counts: Vec<String> = (MIN_RUNS..FEW_RUNS)
            .map(|n| {
                let unit = if n == MIN_RUNS { " runs" } else { "" };
                format!("{} for {n}{unit}", resample_multisets(n))
            })
            .collect();
        notes.push(format!(
            "fewer than {FEW_RUNS} runs: {}; a bootstrap resample of so few runs takes only a few distinct values \
             ({}), so the intervals of these cells, and those that use them, understate the uncertainty and can \
             be a single point",
            few.join(", "),
            counts.join(", ")
        ));
    }

    let (normalised, normalised_notes) = normalised_runs(&models);
    notes.extend(normalised_notes);
    let mut means = BTreeMap::new();
    for model in &normalised {
        let pooled = model.pooled();
        let (point, ci) = aggregate_iqm(model, bootstrap);
        for (env, _) in &model.by_env {
            means.insert(env.clone(), normaliser(env).unwrap_or(f64::NAN));
        }
        stats.push(CellStats {
            env: "all".to_string(),
            model: model.name.clone(),
            n: pooled.len(),
            normalised: true,
            envs: model.by_env.iter().map(|(e, _)| e.clone()).collect(),
            mean: mean(&pooled).unwrap_or(f64::NAN),
            std: sample_std(&pooled),
            median: median(&pooled).unwrap_or(f64::NAN),
            iqm: point,
            iqm_ci: Some(pair(ci)),
            note: None,
        });
    }

    let mut improvement = Vec::new();
    for (i, a) in models.iter().enumerate() {
        for b in &models[i + 1..] {
            let mut shared: Vec<(&String, &[f64], &[f64])> = Vec::new();
            for env in &envs {
                let (Some(runs_a), Some(runs_b)) = (a.runs_on(env), b.runs_on(env)) else {
                    continue;
                };
                if runs_a.len() < MIN_RUNS || runs_b.len() < MIN_RUNS {
                    continue;
                }
                let p = probability_of_improvement(runs_a, runs_b).unwrap_or(f64::NAN);
                let ci = bootstrap.interval(
                    &[runs_a, runs_b],
                    &format!("improvement/{env}/{}/{}", a.name, b.name),
                    |g| probability_of_improvement(&g[0], &g[1]).unwrap_or(f64::NAN),
                );
                improvement.push(Improvement {
                    a: a.name.clone(),
                    b: b.name.clone(),
                    env: env.clone(),
                    p,
                    ci: pair(ci),
                    envs: Vec::new(),
                });
                shared.push((env, runs_a, runs_b));
            }
            if shared.is_empty() {
                notes.push(format!(
                    "{} and {}: no agent where both have at least {MIN_RUNS} runs, so no P({} > {})",
                    a.name, b.name, a.name, b.name
                ));
                continue;
            }
            let groups: Vec<&[f64]> = shared.iter().flat_map(|(_, x, y)| [*x, *y]).collect();
            let owned: Vec<Vec<f64>> = groups.iter().map(|g| g.to_vec()).collect();
            let p = mean_probability_of_improvement(&owned).unwrap_or(f64::NAN);
            let ci = bootstrap.interval(
                &groups,
                &format!("improvement/all/{}/{}", a.name, b.name),
                |g| mean_probability_of_improvement(g).unwrap_or(f64::NAN),
            );
            improvement.push(Improvement {
                a: a.name.clone(),
                b: b.name.clone(),
                env: "all".to_string(),
                p,
                ci: pair(ci),
                envs: shared.iter().map(|(e, _, _)| (*e).clone()).collect(),
            });
        }
    }

    Ok(StatsReport {
        bootstrap: BootstrapInfo {
            method: "percentile",
            confidence: CONFIDENCE,
            resamples: bootstrap.resamples(),
            seed: bootstrap.seed(),
        },
        normalisation: Normalisation {
            by: NORMALISATION,
            means,
        },
        stats,
        improvement,
        notes,
    })
}

fn interval_text(ci: [f64; 2], decimals: usize) -> String {
    format!("[{:.*}, {:.*}]", decimals, ci[0], decimals, ci[1])
}

/// The report as Markdown sections, to follow the table.
pub fn render_markdown(report: &StatsReport) -> String {
    let mut out = String::new();
    let b = &report.bootstrap;
    let percent = b.confidence * 100.0;
    let _ = writeln!(
        out,
        "\n### Statistics per agent and model\n\n\
         IQM: mean of the middle 50% of runs. Intervals: {percent:.0}% {} bootstrap, {} resamples, seed {} \
         (docs/statistics.md).\n",
        b.method, b.resamples, b.seed
    );
    out += "| agent | model | n | mean | std (n−1) | median | IQM | IQM 95% CI |\n";
    out += "|---|---|---|---|---|---|---|---|\n";
    for cell in report.stats.iter().filter(|c| !c.normalised) {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {:.1} | {} | {:.1} | {:.1} | {} |",
            cell.env,
            cell.model,
            cell.n,
            cell.mean,
            cell.std.map(|s| format!("{s:.1}")).unwrap_or_default(),
            cell.median,
            cell.iqm,
            match (&cell.iqm_ci, &cell.note) {
                (Some(ci), _) => interval_text(*ci, 1),
                (None, Some(note)) => note.clone(),
                (None, None) => String::new(),
            }
        );
    }
    let aggregates: Vec<&CellStats> = report.stats.iter().filter(|c| c.normalised).collect();
    if !aggregates.is_empty() {
        let divisors: Vec<String> = report
            .normalisation
            .means
            .iter()
            .map(|(env, m)| format!("{env} {m:.0}"))
            .collect();
        let _ = writeln!(
            out,
            "\n### Across agents: normalised scores\n\n\
             Normalised: {} ({}). IQM of all runs pooled; interval from the stratified bootstrap (runs resampled \
             within each agent).\n",
            report.normalisation.by,
            divisors.join(", ")
        );
        out += "| model | agents | runs | mean | median | IQM | IQM 95% CI |\n";
        out += "|---|---|---|---|---|---|---|\n";
        for cell in aggregates {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {:.3} | {:.3} | {:.3} | {} |",
                cell.model,
                cell.envs.len(),
                cell.n,
                cell.mean,
                cell.median,
                cell.iqm,
                cell.iqm_ci
                    .map(|ci| interval_text(ci, 3))
                    .unwrap_or_default()
            );
        }
    }
    if !report.improvement.is_empty() {
        out += "\n### Probability of improvement P(A > B)\n\n\
                The chance that a run of A scores above a run of B on the same agent, ties counting ½ (the \
                Mann–Whitney statistic); \"all\" is its average over the agents where both have runs, with a \
                stratified bootstrap interval.\n\n";
        out += "| A | B | agent | P(A > B) | 95% CI |\n|---|---|---|---|---|\n";
        for imp in &report.improvement {
            let env = if imp.env == "all" {
                format!(
                    "all ({} agent{})",
                    imp.envs.len(),
                    if imp.envs.len() == 1 { "" } else { "s" }
                )
            } else {
                imp.env.clone()
            };
            let _ = writeln!(
                out,
                "| {} | {} | {env} | {:.3} | {} |",
                imp.a,
                imp.b,
                imp.p,
                interval_text(imp.ci, 3)
            );
        }
    }
    if !report.notes.is_empty() {
        out += "\nNotes:\n";
        for note in &report.notes {
            let _ = writeln!(out, "- {note}");
        }
    }
    out
}

/// Points on the τ axis of a performance profile.
pub const PROFILE_POINTS: usize = 101;

/// A model's performance profile: the fraction of its runs (normalised scores, all agents pooled) above each τ,
/// with the stratified bootstrap band, and its aggregate IQM with interval.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    pub policy: String,
    pub name: String,
    pub runs: usize,
    pub envs: usize,
    pub fraction: Vec<f64>,
    pub band: Vec<Interval>,
    pub iqm: f64,
    pub iqm_ci: Interval,
}

/// The τ values shared by all models' profiles: [`PROFILE_POINTS`] from 0 to a little past the highest
/// normalised score (at least 1, the paper's traditional-graph mean), and the profiles on them.
pub fn profiles(models: &[NormalisedRuns], bootstrap: &Bootstrap) -> (Vec<f64>, Vec<Profile>) {
    let top = models
        .iter()
        .flat_map(|m| m.pooled())
        .fold(1.0f64, f64::max)
        * 1.05;
    let taus: Vec<f64> = (0..PROFILE_POINTS)
        .map(|i| top * i as f64 / (PROFILE_POINTS - 1) as f64)
        .collect();
    let profiles = models
        .iter()
        .map(|model| {
            let (iqm, iqm_ci) = aggregate_iqm(model, bootstrap);
            let band =
                bootstrap.intervals(&model.groups(), &format!("profile/{}", model.name), |g| {
                    performance_profile(&g.concat(), &taus)
                });
            Profile {
                policy: model.policy.clone(),
                name: model.name.clone(),
                runs: model.runs(),
                envs: model.by_env.len(),
                fraction: performance_profile(&model.pooled(), &taus),
                band,
                iqm,
                iqm_ci,
            }
        })
        .collect();
    (taus, profiles)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(env: &str, policy: &str, seed: u64, ret: f64) -> RunSummary {
        RunSummary {
            run_dir: format!("runs/{env}-{policy}-{seed}").into(),
            env: env.into(),
            policy: policy.into(),
            seed,
            iterations: 1,
            global_step: 1,
            final_return_mean: ret,
            final_return_std: 0.0,
            final_returns: vec![ret],
            steps_per_second: 1.0,
        }
    }

    #[test]
    fn stats_report_cells_aggregates_and_pairs() {
        let mut runs = Vec::new();
        for (seed, (c, n)) in [(2671.0, 1335.5), (5342.0, 2671.0), (2671.0, 0.0)]
            .into_iter()
            .enumerate()
        {
            runs.push(summary("hopper", "coordigraph", seed as u64, c));
            runs.push(summary("hopper", "nervenet", seed as u64, n));
        }
        runs.push(summary("zeta", "coordigraph", 0, 1.0));
        runs.push(summary("zeta", "nervenet", 0, 1.0));
        let labels = vec![String::new(); runs.len()];
        let report = stats_report(&runs, &labels, &Bootstrap::new(200, 0).unwrap()).unwrap();
        let cell = &report.stats[0];
        assert_eq!(
            (cell.env.as_str(), cell.model.as_str()),
            ("hopper", "CoordiGraph")
        );
        assert_eq!((cell.n, cell.median, cell.iqm), (3, 2671.0, 10684.0 / 3.0));
        assert!(cell.iqm_ci.is_some() && cell.note.is_none());
        let zeta = report.stats.iter().find(|c| c.env == "zeta").unwrap();
        assert_eq!((zeta.std, zeta.iqm_ci), (None, None));
        assert!(zeta.note.as_deref().unwrap().contains("1 run"), "{zeta:?}");
        // Aggregates: hopper only (zeta has no paper mean), divided by 2671.
        let all: Vec<&CellStats> = report.stats.iter().filter(|c| c.env == "all").collect();
        assert_eq!(all.len(), 2);
        assert_eq!(all[0].iqm, 4.0 / 3.0);
        assert_eq!(all[1].median, 0.5);
        assert_eq!(report.normalisation.means["hopper"], 2671.0);
        // P(CoordiGraph > Traditional graph) on hopper: of 9 pairs 7 above and 2 tied (2671 = 2671) → 8 / 9;
        // "all" is hopper alone (zeta has one run each).
        assert_eq!(report.improvement.len(), 2);
        assert_eq!(report.improvement[0].p, 8.0 / 9.0);
        assert_eq!(report.improvement[1].env, "all");
        assert_eq!(report.improvement[1].envs, ["hopper"]);
        assert!(report
            .notes
            .iter()
            .any(|n| n.starts_with("zeta not in the paper's Table 2")));
    }
}
