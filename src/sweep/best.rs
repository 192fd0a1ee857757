//! The best settings per agent and model of a sweep, by [`CRITERION`].

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use serde::Serialize;
use serde_json::Value;

use super::plan::{SweepDir, SweepPlan};
use crate::report::paper::{env_rank, model_rank};
use crate::report::stats::mean_std;
use crate::run::train::{load_summary, SUMMARY_JSON};

/// How settings are ranked.
pub const CRITERION: &str = "highest mean over seeds of the final evaluation's average reward (summary.json \
     final_return_mean), ties broken by the smaller std over seeds; only settings whose every seed has finished are \
     ranked";

/// One setting (a base config and a point of the space) over its seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SettingResult {
    pub base: PathBuf,
    pub settings: BTreeMap<String, Value>,
    /// (seed, average reward) of the finished seeds.
    pub returns: Vec<(u64, f64)>,
    pub planned_seeds: usize,
    pub mean: f64,
    pub std: f64,
    pub runs: Vec<PathBuf>,
}

impl SettingResult {
    pub fn complete(&self) -> bool {
        self.returns.len() == self.planned_seeds
    }
}

/// The ranking of one agent and model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AgentBest {
    pub env: String,
    pub policy: String,
    /// Complete settings, best first.
    pub ranked: Vec<SettingResult>,
    /// Settings with some seeds still unfinished.
    pub incomplete: usize,
}

impl AgentBest {
    pub fn best(&self) -> Option<&SettingResult> {
        self.ranked.first()
    }
}

/// Groups the sweep's runs by agent, model and setting and ranks the complete settings.
pub fn best_settings(sweep: &SweepDir, plan: &SweepPlan) -> anyhow::Result<Vec<AgentBest>> {
    type Key = (String, String, usize, String);
    let mut groups: BTreeMap<Key, SettingResult> = BTreeMap::new();
    for run in &plan.runs {
        let key = (
            run.env.clone(),
            run.policy.clone(),
            run.base,
            serde_json::to_string(&run.settings).expect("settings serialise"),
        );
        let group = groups.entry(key).or_insert_with(|| SettingResult {
            base: plan.bases[run.base].path.clone(),
            settings: run.settings.clone(),
            returns: Vec::new(),
            planned_seeds: 0,
            mean: f64::NAN,
            std: f64::NAN,
            runs: Vec::new(),
        });
        group.planned_seeds += 1;
        let dir = sweep.run_dir(run);
        if dir.join(SUMMARY_JSON).is_file() {
            let summary = load_summary(&dir)?;
            group.returns.push((run.seed, summary.final_return_mean));
            group.runs.push(dir);
        }
    }
    let mut agents: BTreeMap<(String, String), AgentBest> = BTreeMap::new();
    for ((env, policy, _, _), mut group) in groups {
        let agent = agents
            .entry((env.clone(), policy.clone()))
            .or_insert_with(|| AgentBest {
                env,
                policy,
                ranked: Vec::new(),
                incomplete: 0,
            });
        if !group.complete() {
            agent.incomplete += 1;
            continue;
        }
        let returns: Vec<f64> = group.returns.iter().map(|(_, r)| *r).collect();
        (group.mean, group.std) = mean_std(&returns).expect("a complete setting has a seed");
        agent.ranked.push(group);
    }
    let mut agents: Vec<AgentBest> = agents.into_values().collect();
    for agent in &mut agents {
        // Stable sort: equal mean and std keep plan order.
        agent
            .ranked
            .sort_by(|a, b| b.mean.total_cmp(&a.mean).then(a.std.total_cmp(&b.std)));
    }
    agents.sort_by(|a, b| {
        (env_rank(&a.env), model_rank(&a.policy)).cmp(&(env_rank(&b.env), model_rank(&b.policy)))
    });
    Ok(agents)
}

/// `key=value` pairs of a setting, or `(base config only)`.
pub fn describe_settings(settings: &BTreeMap<String, Value>) -> String {
    if settings.is_empty() {
        return "(base config only)".into();
    }
    settings
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The best setting of each agent and model, with its runs (ready for `coordigraph table`).
pub fn render_best(agents: &[AgentBest]) -> String {
    let mut out = format!("best settings per agent; criterion: {CRITERION}\n");
    for agent in agents {
        let complete = agent.ranked.len();
        let total = complete + agent.incomplete;
        match agent.best() {
            Some(best) => {
                let seeds: Vec<String> = best.returns.iter().map(|(s, _)| s.to_string()).collect();
                let _ = writeln!(
                    out,
                    "{} {}: {} from {}: {:.1} ± {:.1} over seeds {} ({complete} of {total} settings complete)",
                    agent.env,
                    agent.policy,
                    describe_settings(&best.settings),
                    best.base.display(),
                    best.mean,
                    best.std,
                    seeds.join(", "),
                );
                let runs: Vec<String> = best.runs.iter().map(|r| r.display().to_string()).collect();
                let _ = writeln!(out, "  runs: {}", runs.join(" "));
                if let Some(second) = agent.ranked.get(1) {
                    let _ = writeln!(
                        out,
                        "  runner-up: {}: {:.1} ± {:.1}",
                        describe_settings(&second.settings),
                        second.mean,
                        second.std
                    );
                }
            }
            None => {
                let _ = writeln!(
                    out,
                    "{} {}: no setting has finished all its seeds yet (0 of {total} complete)",
                    agent.env, agent.policy
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::RunSummary;
    use crate::sweep::plan::{PlannedBase, PlannedRun};
    use crate::sweep::SlurmSettings;
    use serde_json::json;

    /// A plan of hopper MLP runs over `lr` × seeds 0 and 1, with the given returns written as summaries
    /// (`None`: the run has not finished).
    fn sweep_with(returns: &[(f64, [Option<f64>; 2])]) -> (tempfile::TempDir, SweepDir, SweepPlan) {
        let tmp = tempfile::tempdir().unwrap();
        let sweep = SweepDir::new(tmp.path());
        let mut runs = Vec::new();
        for (lr, seeds) in returns {
            for (seed, result) in seeds.iter().enumerate() {
                let run = PlannedRun {
                    index: runs.len(),
                    name: format!("hopper-mlp-lr={lr}-s{seed}"),
                    base: 0,
                    env: "hopper".into(),
                    policy: "mlp".into(),
                    seed: seed as u64,
                    settings: [("ppo.lr".to_string(), json!(lr))].into(),
                    threads: 1,
                    threads_unset: false,
                    total_steps: 1,
                    total_iterations: 1,
                    config_hash: String::new(),
                };
                if let Some(r) = result {
                    let dir = sweep.run_dir(&run);
                    std::fs::create_dir_all(&dir).unwrap();
                    let summary = RunSummary {
                        run_dir: dir.clone(),
                        env: "hopper".into(),
                        policy: "mlp".into(),
                        seed: seed as u64,
                        iterations: 1,
                        global_step: 1,
                        final_return_mean: *r,
                        final_return_std: 0.0,
                        final_returns: vec![*r],
                        steps_per_second: 1.0,
                    };
                    std::fs::write(
                        dir.join(SUMMARY_JSON),
                        serde_json::to_string(&summary).unwrap(),
                    )
                    .unwrap();
                }
                runs.push(run);
            }
        }
        let plan = SweepPlan {
            name: "t".into(),
            source: "t.json".into(),
            bases: vec![PlannedBase {
                path: "base.json".into(),
                config: json!({}),
            }],
            runs,
            slurm: SlurmSettings::default(),
        };
        (tmp, sweep, plan)
    }

    fn lrs(agent: &AgentBest) -> Vec<f64> {
        agent
            .ranked
            .iter()
            .map(|s| s.settings["ppo.lr"].as_f64().unwrap())
            .collect()
    }

    #[test]
    fn the_highest_mean_wins_and_ties_go_to_the_smaller_std() {
        let (_tmp, sweep, plan) = sweep_with(&[
            (1.0, [Some(100.0), Some(300.0)]), // 200 ± 100
            (2.0, [Some(190.0), Some(210.0)]), // 200 ± 10: same mean, smaller spread
            (3.0, [Some(150.0), Some(160.0)]), // 155
            (4.0, [Some(900.0), None]),        // incomplete: not ranked however good
        ]);
        let agents = best_settings(&sweep, &plan).unwrap();
        assert_eq!(agents.len(), 1);
        let agent = &agents[0];
        assert_eq!(lrs(agent), [2.0, 1.0, 3.0]);
        assert_eq!(agent.incomplete, 1);
        let best = agent.best().unwrap();
        assert_eq!((best.mean, best.std), (200.0, 10.0));
        assert_eq!(best.returns, [(0, 190.0), (1, 210.0)]);
        let text = render_best(&agents);
        assert!(text.contains("hopper mlp: ppo.lr=2.0 from base.json: 200.0 ± 10.0 over seeds 0, 1 (3 of 4 settings complete)"), "{text}");
        assert!(
            text.contains("runner-up: ppo.lr=1.0: 200.0 ± 100.0"),
            "{text}"
        );
    }

    #[test]
    fn an_agent_with_nothing_complete_says_so() {
        let (_tmp, sweep, plan) = sweep_with(&[(1.0, [None, Some(1.0)])]);
        let agents = best_settings(&sweep, &plan).unwrap();
        assert!(agents[0].best().is_none());
        assert!(render_best(&agents)
            .contains("hopper mlp: no setting has finished all its seeds yet (0 of 1 complete)"));
    }
}
