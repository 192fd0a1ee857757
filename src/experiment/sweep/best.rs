//! The best settings per agent and model of a sweep, by [`CRITERION`].

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use serde::Serialize;
use serde_json::Value;

use super::plan::{SweepDir, SweepPlan};
use crate::experiment::paper::{env_rank, model_rank};
use crate::experiment::stats::mean_std;
use crate::experiment::table::load_summary;
use crate::experiment::train::SUMMARY_JSON;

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
