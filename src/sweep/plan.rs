//! A sweep expanded into its runs: one per (base config, point of the search space, seed), each with a
//! deterministic directory name made from its settings. The plan is written to `<sweep>/sweep.json` (the
//! manifest) so that every process working on the sweep — local workers, Slurm tasks, `sweep status` — reads the
//! same runs without the sweep file or its base configs.
//!
//! ```text
//! <sweep>/sweep.json          the plan: base configs (with `set` applied) and the runs
//! <sweep>/runs/<run name>/    one run directory per run (see run_dir.rs), locked while a process trains it
//! <sweep>/logs/<run name>.log output of the processes that trained it
//! <sweep>/slurm/              job scripts, job ids (jobs.jsonl) and Slurm's output files
//! ```

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::spec::{SlurmSettings, SweepFile};
use crate::run::atomic_file::write_atomic;
use crate::run::config::TrainConfig;
use crate::run::overrides::apply_override;

/// The manifest's file name inside a sweep directory.
pub const SWEEP_JSON: &str = "sweep.json";
/// Grids larger than this are refused (a typo in a grid, not a sweep anyone runs); sample them with `random`.
pub const MAX_RUNS: usize = 100_000;
/// Longest settings part of a run name before it is replaced by a hash of the settings.
const MAX_SETTINGS_NAME: usize = 160;

/// A base config as the runs start from it: the file's JSON with the sweep's `set` applied.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedBase {
    pub path: PathBuf,
    pub config: Value,
}

/// One run of the sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedRun {
    /// Position in the plan: `sweep run-one DIR --index I` trains run I.
    pub index: usize,
    /// Its directory's name under `<sweep>/runs/`, made from the settings.
    pub name: String,
    /// Index into [`SweepPlan::bases`].
    pub base: usize,
    pub env: String,
    pub policy: String,
    pub seed: u64,
    /// The swept keys' values for this run (dotted key → JSON value).
    pub settings: BTreeMap<String, Value>,
    /// `run.threads` resolved on the machine that planned the sweep.
    pub threads: usize,
    /// Whether `run.threads` was 0 ("every core"), which Slurm cannot size a task for.
    pub threads_unset: bool,
    pub total_steps: u64,
    pub total_iterations: u64,
    /// Hash of the run's resolved config (`TrainConfig::config_hash`).
    pub config_hash: String,
}

/// A whole sweep: where it came from, its bases and its runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepPlan {
    pub name: String,
    pub source: PathBuf,
    pub bases: Vec<PlannedBase>,
    pub runs: Vec<PlannedRun>,
    pub slurm: SlurmSettings,
}

impl SweepPlan {
    /// Expands a sweep file: loads its bases, applies `set`, enumerates the points and seeds, and checks every
    /// run's config (so a bad value never starts a sweep).
    pub fn from_file(file: &SweepFile) -> anyhow::Result<SweepPlan> {
        let spec = &file.spec;
        let mut bases = Vec::new();
        for (i, path) in file.base_paths().into_iter().enumerate() {
            let text = std::fs::read_to_string(&path).with_context(|| {
                format!(
                    "{}: bases[{i}]: cannot read {}",
                    file.path.display(),
                    path.display()
                )
            })?;
            let mut config: Value = serde_json::from_str(&text)
                .with_context(|| format!("{}: not valid JSON", path.display()))?;
            for (key, value) in &spec.set {
                set_key(&mut config, key, value)
                    .map_err(|e| anyhow::anyhow!("{}: set.{key}: {e}", file.path.display()))?;
            }
            bases.push(PlannedBase { path, config });
        }
        let points = points(
            spec.space(),
            spec.random.as_ref().map(|r| (r.draws, r.seed)),
        )
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.path.display()))?;
        let mut runs = Vec::new();
        for (base_index, base) in bases.iter().enumerate() {
            for point in &points {
                for &seed in &spec.seeds {
                    let config = run_config(&base.config, point, seed).map_err(|e| {
                        anyhow::anyhow!(
                            "{}: the run on {} with {} fails its config check: {e:#}",
                            file.path.display(),
                            base.path.display(),
                            describe(point, seed),
                        )
                    })?;
                    runs.push(planned_run(
                        runs.len(),
                        base_index,
                        &config,
                        point,
                        spec.space(),
                    ));
                    if runs.len() > MAX_RUNS {
                        bail!(
                            "{}: more than {MAX_RUNS} runs; sample the space with `random` instead of `grid`",
                            file.path.display()
                        );
                    }
                }
            }
        }
        check_unique_names(&runs)?;
        Ok(SweepPlan {
            name: file.name(),
            source: file.path.clone(),
            bases,
            runs,
            slurm: spec.slurm.clone(),
        })
    }

    /// A plan of single runs, one per (config file, `--set` overrides) (the regression check's runs).
    pub fn from_configs(
        name: &str,
        configs: &[(PathBuf, Vec<String>)],
    ) -> anyhow::Result<SweepPlan> {
        let mut bases = Vec::new();
        let mut runs = Vec::new();
        for (path, overrides) in configs {
            let config = TrainConfig::from_file(path, overrides)?;
            // The resolved config is the base, so the run is exactly this file with these overrides.
            let value: Value =
                serde_json::from_str(&config.to_json_pretty()).expect("a resolved config is JSON");
            runs.push(planned_run(
                runs.len(),
                bases.len(),
                &config,
                &BTreeMap::new(),
                &BTreeMap::new(),
            ));
            bases.push(PlannedBase {
                path: path.clone(),
                config: value,
            });
        }
        check_unique_names(&runs)?;
        Ok(SweepPlan {
            name: name.to_string(),
            source: PathBuf::new(),
            bases,
            runs,
            slurm: SlurmSettings::default(),
        })
    }

    /// The run's full config, rebuilt from its base, settings and seed; errors if it no longer matches the plan.
    pub fn config(&self, index: usize) -> anyhow::Result<TrainConfig> {
        let run = self.run(index)?;
        let base = &self.bases[run.base];
        let config = run_config(&base.config, &run.settings, run.seed)
            .with_context(|| format!("run {index} ({}): config", run.name))?;
        if config.config_hash() != run.config_hash {
            bail!(
                "run {index} ({}): its config now resolves to hash {}, not the planned {} (was the binary \
                 changed since the sweep was planned?)",
                run.name,
                config.config_hash(),
                run.config_hash
            );
        }
        Ok(config)
    }

    pub fn run(&self, index: usize) -> anyhow::Result<&PlannedRun> {
        self.runs.get(index).with_context(|| {
            format!(
                "--index {index}: the sweep has {} runs (0-{})",
                self.runs.len(),
                self.runs.len().saturating_sub(1)
            )
        })
    }

    /// Writes the manifest into `dir`, or checks that the one already there plans the same runs.
    pub fn write_manifest(&self, dir: &Path) -> anyhow::Result<()> {
        let path = dir.join(SWEEP_JSON);
        if path.exists() {
            let existing = SweepPlan::read_manifest(dir)?;
            if existing.runs != self.runs || existing.bases != self.bases {
                bail!(
                    "{} holds a different sweep (its {SWEEP_JSON} plans other runs: was the sweep file or a base \
                     config changed?); use another --out, or delete {} to replan",
                    dir.display(),
                    path.display()
                );
            }
            if existing.slurm == self.slurm {
                return Ok(());
            }
        }
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let text = serde_json::to_string_pretty(self).expect("a plan serialises") + "\n";
        write_atomic(&path, text.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))
    }

    /// Reads `<dir>/sweep.json`.
    pub fn read_manifest(dir: &Path) -> anyhow::Result<SweepPlan> {
        let path = dir.join(SWEEP_JSON);
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "{} is not a sweep directory ({} missing)",
                dir.display(),
                path.display()
            )
        })?;
        serde_json::from_str(&text)
            .with_context(|| format!("{} is not a sweep manifest", path.display()))
    }

    /// The largest `run.threads` of the runs: what one worker or Slurm task needs.
    pub fn max_threads(&self) -> usize {
        self.runs.iter().map(|r| r.threads).max().unwrap_or(1)
    }
}

/// Where a sweep keeps each run's files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SweepDir {
    root: PathBuf,
}

impl SweepDir {
    pub fn new(root: impl Into<PathBuf>) -> SweepDir {
        SweepDir { root: root.into() }
    }

    pub fn path(&self) -> &Path {
        &self.root
    }

    pub fn run_dir(&self, run: &PlannedRun) -> PathBuf {
        self.root.join("runs").join(&run.name)
    }

    pub fn log_path(&self, run: &PlannedRun) -> PathBuf {
        self.root.join("logs").join(format!("{}.log", run.name))
    }

    pub fn slurm_dir(&self) -> PathBuf {
        self.root.join("slurm")
    }
}

/// Sets one dotted key to a JSON value, exactly as `--set key=<value as JSON>` would.
fn set_key(config: &mut Value, key: &str, value: &Value) -> anyhow::Result<()> {
    let arg = format!(
        "{key}={}",
        serde_json::to_string(value).expect("JSON serialises")
    );
    apply_override(config, &arg).map_err(|e| anyhow::anyhow!("{}", e.reason))
}

/// Base + settings + seed, typed and validated.
fn run_config(
    base: &Value,
    settings: &BTreeMap<String, Value>,
    seed: u64,
) -> anyhow::Result<TrainConfig> {
    let mut value = base.clone();
    for (key, setting) in settings {
        set_key(&mut value, key, setting).with_context(|| key.clone())?;
    }
    set_key(&mut value, "run.seed", &Value::from(seed))?;
    Ok(TrainConfig::from_value(value, &[])?)
}

fn planned_run(
    index: usize,
    base: usize,
    config: &TrainConfig,
    settings: &BTreeMap<String, Value>,
    space: &BTreeMap<String, Vec<Value>>,
) -> PlannedRun {
    PlannedRun {
        index,
        name: run_name(config, settings, space),
        base,
        env: config.env.name.clone(),
        policy: config.policy.kind().to_string(),
        seed: config.run.seed,
        settings: settings.clone(),
        threads: config.run.resolved_threads(),
        threads_unset: config.run.threads == 0,
        total_steps: config.ppo.total_steps,
        total_iterations: config.ppo.total_steps / config.ppo.batch_size() as u64,
        config_hash: config.config_hash(),
    }
}

/// The points of the space: all of them, or `draws` distinct ones drawn with `seed`. No keys: one empty point.
fn points(
    space: &BTreeMap<String, Vec<Value>>,
    random: Option<(usize, u64)>,
) -> anyhow::Result<Vec<BTreeMap<String, Value>>> {
    let sizes: Vec<usize> = space.values().map(Vec::len).collect();
    let total = sizes.iter().try_fold(1usize, |n, s| n.checked_mul(*s));
    let indices: Vec<usize> = match (random, total) {
        (Some((draws, seed)), Some(total)) => {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut chosen = rand::seq::index::sample(&mut rng, total, draws).into_vec();
            chosen.sort_unstable();
            chosen
        }
        (None, Some(total)) if total <= MAX_RUNS => (0..total).collect(),
        _ => bail!(
            "the grid has more than {MAX_RUNS} points; sample it with `random` instead of `grid`"
        ),
    };
    Ok(indices
        .into_iter()
        .map(|mut index| {
            // Mixed radix, the last key varying fastest.
            let mut point = BTreeMap::new();
            for ((key, values), size) in space.iter().zip(&sizes).rev() {
                point.insert(key.clone(), values[index % size].clone());
                index /= size;
            }
            point
        })
        .collect())
}

/// `<config name>-<env>-<policy>-<key=value,...>-s<seed>`; the settings part becomes `h<crc32>` when long.
fn run_name(
    config: &TrainConfig,
    settings: &BTreeMap<String, Value>,
    space: &BTreeMap<String, Vec<Value>>,
) -> String {
    let mut parts = Vec::new();
    if let Some(name) = config.name.as_deref().filter(|n| !n.is_empty()) {
        parts.push(safe(name));
    }
    parts.push(safe(&config.env.name));
    parts.push(config.policy.kind().to_string());
    if !settings.is_empty() {
        let text = settings
            .iter()
            .map(|(key, value)| format!("{}={}", short_key(key, space), value_label(value)))
            .collect::<Vec<_>>()
            .join(",");
        let text = safe(&text);
        parts.push(if text.len() <= MAX_SETTINGS_NAME {
            text
        } else {
            let json = serde_json::to_vec(settings).expect("settings serialise");
            format!("h{:08x}", crc32fast::hash(&json))
        });
    }
    parts.push(format!("s{}", config.run.seed));
    parts.join("-")
}

/// The key's last segment, or the whole key when another swept key ends the same way.
fn short_key<'a>(key: &'a str, space: &BTreeMap<String, Vec<Value>>) -> &'a str {
    let last = key.rsplit('.').next().unwrap_or(key);
    let clashes = space
        .keys()
        .filter(|k| k.rsplit('.').next() == Some(last))
        .count();
    if clashes > 1 {
        key
    } else {
        last
    }
}

/// A value as it reads in a folder name: `0.0003`, `adaptive`, `true`, `256x256`.
fn value_label(value: &Value) -> String {
    match value {
        Value::String(s) => s.clone(),
        Value::Array(items) => items.iter().map(value_label).collect::<Vec<_>>().join("x"),
        other => other.to_string(),
    }
}

fn safe(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "_.+=,".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn describe(settings: &BTreeMap<String, Value>, seed: u64) -> String {
    let mut parts: Vec<String> = settings.iter().map(|(k, v)| format!("{k}={v}")).collect();
    parts.push(format!("seed {seed}"));
    parts.join(", ")
}

fn check_unique_names(runs: &[PlannedRun]) -> anyhow::Result<()> {
    let mut seen: HashMap<&str, usize> = HashMap::new();
    for run in runs {
        if let Some(first) = seen.insert(&run.name, run.index) {
            bail!(
                "runs {first} and {} would share the directory {:?}; give their base configs distinct `name`s",
                run.index,
                run.name
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn space(value: Value) -> BTreeMap<String, Vec<Value>> {
        serde_json::from_value(value).unwrap()
    }

    #[test]
    fn a_grid_is_the_full_product_with_the_last_key_fastest() {
        let s = space(json!({"a": [1, 2], "b": ["x", "y", "z"]}));
        let all = points(&s, None).unwrap();
        assert_eq!(all.len(), 6);
        assert_eq!(all[0], space_point(json!({"a": 1, "b": "x"})));
        assert_eq!(all[1], space_point(json!({"a": 1, "b": "y"})));
        assert_eq!(all[5], space_point(json!({"a": 2, "b": "z"})));
        assert_eq!(
            points(&BTreeMap::new(), None).unwrap(),
            vec![BTreeMap::new()]
        );
    }

    fn space_point(value: Value) -> BTreeMap<String, Value> {
        serde_json::from_value(value).unwrap()
    }

    #[test]
    fn a_random_sample_is_distinct_seeded_and_a_subset_of_the_grid() {
        let s = space(json!({"a": [1, 2, 3, 4], "b": [1, 2, 3, 4, 5]}));
        let grid = points(&s, None).unwrap();
        let draw = points(&s, Some((7, 11))).unwrap();
        assert_eq!(draw.len(), 7);
        assert_eq!(
            draw,
            points(&s, Some((7, 11))).unwrap(),
            "same seed, same draw"
        );
        assert_ne!(draw, points(&s, Some((7, 12))).unwrap());
        for (i, p) in draw.iter().enumerate() {
            assert!(grid.contains(p));
            assert!(!draw[..i].contains(p), "draws are distinct");
        }
        assert_eq!(points(&s, Some((20, 0))).unwrap().len(), 20);
    }

    #[test]
    fn run_names_follow_the_settings() {
        let config =
            TrainConfig::from_value(json!({"env": {"name": "hopper"}}), &["run.seed=3".into()])
                .unwrap();
        let s = space(json!({"ppo.lr": [0.0003], "policy.actor_hidden": [[64, 64]], "x.lr": [1]}));
        let settings = space_point(json!({"ppo.lr": 0.0003, "policy.actor_hidden": [64, 64]}));
        assert_eq!(
            run_name(&config, &settings, &s),
            "hopper-mlp-actor_hidden=64x64,ppo.lr=0.0003-s3"
        );
        assert_eq!(run_name(&config, &BTreeMap::new(), &s), "hopper-mlp-s3");
        let long: BTreeMap<String, Value> =
            (0..40).map(|i| (format!("k{i}"), json!("value"))).collect();
        let name = run_name(&config, &long, &BTreeMap::new());
        assert!(
            name.starts_with("hopper-mlp-h") && name.ends_with("-s3") && name.len() < 40,
            "{name}"
        );
        assert_eq!(value_label(&json!("a b/c")), "a b/c");
        assert_eq!(safe("a b/c"), "a_b_c");
    }
}
