//! The sweep file: which base configs to train, over which settings (a grid or a random sample of one) and
//! which seeds, plus the resources a Slurm job needs. Typed like the training config: unknown keys are errors
//! and every error names its key path (`grid.ppo.lr: ...`).
//!
//! ```json
//! {
//!   "name": "example",
//!   "bases": ["../mlp/hopper.json"],
//!   "set": {"ppo.total_steps": 40960},
//!   "grid": {"ppo.lr": [0.0001, 0.0003]},
//!   "seeds": [0, 1],
//!   "slurm": {"time": "00:30:00", "mem": "2G"}
//! }
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// A sweep as written in its file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// Names the default output folder `runs/sweeps/<name>`; defaults to the file's stem.
    #[serde(default)]
    pub name: Option<String>,
    /// Training configs, relative to the sweep file's folder; every setting and seed runs on each of them.
    pub bases: Vec<PathBuf>,
    /// Keys set on every base before the swept ones, applied like `--set` (value as JSON). Setting a whole
    /// section (`"policy": {"kind": "coordigraph"}`) replaces it.
    #[serde(default)]
    pub set: BTreeMap<String, Value>,
    /// Cartesian product over these keys.
    #[serde(default)]
    pub grid: Option<BTreeMap<String, Vec<Value>>>,
    /// A sample of distinct points of the product over its keys.
    #[serde(default)]
    pub random: Option<RandomSearch>,
    /// `run.seed` of each run; every setting is trained once per seed.
    pub seeds: Vec<u64>,
    #[serde(default)]
    pub slurm: SlurmSettings,
}

/// `draws` distinct points drawn uniformly, without replacement, from the product over `keys`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomSearch {
    pub draws: usize,
    /// Seed of the draw, so the same file always gives the same runs.
    pub seed: u64,
    pub keys: BTreeMap<String, Vec<Value>>,
}

/// Resources of each Slurm task (`--backend slurm`); `cpus-per-task` is the runs' `run.threads`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlurmSettings {
    /// Time limit per task, in Slurm's format (`MM`, `HH:MM:SS`, `D-HH:MM:SS`, ...).
    pub time: String,
    /// Memory per task (`--mem`), a number with an optional K/M/G/T suffix.
    pub mem: String,
    /// Partition to submit to; `null` uses the cluster's default.
    pub partition: Option<String>,
    /// Tasks of the array running at once (`--array=...%N`); `null` leaves it to the scheduler.
    pub max_parallel: Option<usize>,
}

/// One task's time limit when the sweep file states none: the paper trained each run for about 16 hours.
pub const DEFAULT_SLURM_TIME: &str = "24:00:00";
/// One task's memory when the sweep file states none: a run of the largest agent (Humanoid, 16 environments)
/// stays well under it.
pub const DEFAULT_SLURM_MEM: &str = "4G";

impl Default for SlurmSettings {
    fn default() -> Self {
        SlurmSettings {
            time: DEFAULT_SLURM_TIME.to_string(),
            mem: DEFAULT_SLURM_MEM.to_string(),
            partition: None,
            max_parallel: None,
        }
    }
}

impl SlurmSettings {
    fn validate(&self) -> Result<(), String> {
        if !is_slurm_time(&self.time) {
            return Err(format!(
                "slurm.time: expected a Slurm time limit such as \"90\", \"02:00:00\" or \"1-12:00:00\", got {:?}",
                self.time
            ));
        }
        if !is_slurm_memory(&self.mem) {
            return Err(format!(
                "slurm.mem: expected a size such as \"4G\" or \"500M\", got {:?}",
                self.mem
            ));
        }
        if self.max_parallel == Some(0) {
            return Err("slurm.max_parallel: must be at least 1 (or null), got 0".into());
        }
        if let Some(partition) = &self.partition {
            if partition.is_empty() || partition.chars().any(|c| c.is_whitespace()) {
                return Err(format!(
                    "slurm.partition: must be a partition name without spaces, got {partition:?}"
                ));
            }
        }
        Ok(())
    }
}

/// Slurm's accepted time formats: `M`, `M:S`, `H:M:S`, `D-H`, `D-H:M`, `D-H:M:S`.
fn is_slurm_time(text: &str) -> bool {
    let numbers = |part: &str, max_fields: usize| {
        let fields: Vec<&str> = part.split(':').collect();
        fields.len() <= max_fields
            && fields
                .iter()
                .all(|f| !f.is_empty() && f.chars().all(|c| c.is_ascii_digit()))
    };
    match text.split_once('-') {
        Some((days, rest)) => numbers(days, 1) && numbers(rest, 3),
        None => numbers(text, 3),
    }
}

fn is_slurm_memory(text: &str) -> bool {
    let digits = text.trim_end_matches(['K', 'M', 'G', 'T']);
    text.len() - digits.len() <= 1
        && !digits.is_empty()
        && digits.chars().all(|c| c.is_ascii_digit())
}

/// A loaded sweep file and where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepFile {
    pub path: PathBuf,
    pub spec: SweepSpec,
}

impl SweepFile {
    /// Reads and checks a sweep file; messages start with the file's path and the key path.
    pub fn load(path: impl AsRef<Path>) -> anyhow::Result<SweepFile> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read sweep file {}", path.display()))?;
        let value: Value = serde_json::from_str(&text)
            .with_context(|| format!("{}: not valid JSON", path.display()))?;
        let spec: SweepSpec =
            typed(value).map_err(|message| anyhow::anyhow!("{}: {message}", path.display()))?;
        spec.validate()
            .map_err(|message| anyhow::anyhow!("{}: {message}", path.display()))?;
        Ok(SweepFile {
            path: path.to_path_buf(),
            spec,
        })
    }

    /// The sweep's name: its `name`, else the file's stem.
    pub fn name(&self) -> String {
        self.spec.name.clone().unwrap_or_else(|| {
            self.path
                .file_stem()
                .map_or("sweep".into(), |s| s.to_string_lossy().into_owned())
        })
    }

    /// The base config files, resolved against the sweep file's folder.
    pub fn base_paths(&self) -> Vec<PathBuf> {
        let folder = self.path.parent().unwrap_or(Path::new(""));
        self.spec.bases.iter().map(|b| folder.join(b)).collect()
    }
}

impl SweepSpec {
    /// The swept keys and their values: the grid's, or the random search's.
    pub fn space(&self) -> &BTreeMap<String, Vec<Value>> {
        static EMPTY: BTreeMap<String, Vec<Value>> = BTreeMap::new();
        match (&self.grid, &self.random) {
            (Some(grid), _) => grid,
            (None, Some(random)) => &random.keys,
            (None, None) => &EMPTY,
        }
    }

    /// Checks what typing cannot: non-empty lists, no duplicates, keys that do not overlap.
    pub fn validate(&self) -> Result<(), String> {
        if let Some(name) = &self.name {
            if name.is_empty() || name.contains('/') {
                return Err(format!(
                    "name: must be a non-empty folder name without '/', got {name:?}"
                ));
            }
        }
        if self.bases.is_empty() {
            return Err("bases: needs at least one training config".into());
        }
        if self.seeds.is_empty() {
            return Err("seeds: needs at least one seed".into());
        }
        if let Some(seed) = duplicate(&self.seeds) {
            return Err(format!("seeds: {seed} is listed twice"));
        }
        let section = match (&self.grid, &self.random) {
            (Some(_), Some(_)) => {
                return Err("grid, random: a sweep has a grid or a random sample, not both".into())
            }
            (Some(_), None) => "grid",
            (None, Some(random)) => {
                if random.draws == 0 {
                    return Err("random.draws: must be at least 1, got 0".into());
                }
                "random.keys"
            }
            (None, None) => "grid",
        };
        check_keys("set", self.set.keys())?;
        check_keys(section, self.space().keys())?;
        for (key, values) in self.space() {
            if values.is_empty() {
                return Err(format!("{section}.{key}: needs at least one value"));
            }
            if let Some(value) = duplicate(values) {
                return Err(format!("{section}.{key}: {value} is listed twice"));
            }
            if self.set.contains_key(key) {
                return Err(format!(
                    "{section}.{key}: is also under `set`; a key is either fixed or swept"
                ));
            }
        }
        if let Some(random) = &self.random {
            let points = self
                .space()
                .values()
                .try_fold(1usize, |n, values| n.checked_mul(values.len()));
            if let Some(points) = points.filter(|p| random.draws > *p) {
                return Err(format!(
                    "random.draws: {} distinct draws asked for, but random.keys has only {points} points",
                    random.draws
                ));
            }
        }
        self.slurm.validate()
    }
}

/// Keys must be dotted config paths, not `run.seed` (that is what `seeds` sets), and none the prefix of another
/// (their order of application would matter).
fn check_keys<'a>(section: &str, keys: impl Iterator<Item = &'a String>) -> Result<(), String> {
    let keys: Vec<&String> = keys.collect();
    for key in &keys {
        if key.is_empty() || key.split('.').any(str::is_empty) {
            return Err(format!(
                "{section}: key {key:?} is not a dotted config path"
            ));
        }
        if key.as_str() == "run.seed" {
            return Err(format!("{section}.run.seed: seeds are set by `seeds`"));
        }
        if let Some(longer) = keys.iter().find(|k| k.starts_with(&format!("{key}."))) {
            return Err(format!(
                "{section}.{key}: overlaps {section}.{longer}; set one or the other"
            ));
        }
    }
    Ok(())
}

fn duplicate<T: PartialEq + std::fmt::Display>(items: &[T]) -> Option<String> {
    items
        .iter()
        .enumerate()
        .find(|(i, item)| items[..*i].contains(item))
        .map(|(_, item)| item.to_string())
}

/// Deserialises with the path of the failing key in front of serde's message.
pub(crate) fn typed<T: DeserializeOwned>(value: Value) -> Result<T, String> {
    serde_path_to_error::deserialize(value).map_err(|error| {
        let path = error.path().to_string();
        let inner = error.into_inner();
        if path == "." {
            inner.to_string()
        } else {
            format!("{path}: {inner}")
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn spec(value: Value) -> Result<SweepSpec, String> {
        let spec: SweepSpec = typed(value)?;
        spec.validate()?;
        Ok(spec)
    }

    fn minimal() -> Value {
        json!({"bases": ["a.json"], "seeds": [0]})
    }

    fn with(key: &str, value: Value) -> Value {
        let mut v = minimal();
        v[key] = value;
        v
    }

    #[test]
    fn a_minimal_sweep_takes_the_defaults() {
        let s = spec(minimal()).unwrap();
        assert!(s.space().is_empty());
        assert_eq!(s.slurm.time, DEFAULT_SLURM_TIME);
        assert_eq!(s.slurm.mem, DEFAULT_SLURM_MEM);
    }

    #[test]
    fn unknown_keys_and_wrong_types_name_their_path() {
        let error = spec(with("grd", json!({}))).unwrap_err();
        assert!(error.starts_with("grd: unknown field `grd`"), "{error}");
        let error = spec(with("slurm", json!({"tme": "1"}))).unwrap_err();
        assert!(error.starts_with("slurm.tme: unknown field"), "{error}");
        let error = spec(with("random", json!({"draws": 2, "seed": 0, "key": {}}))).unwrap_err();
        assert!(error.starts_with("random.key: unknown field"), "{error}");
        let error = spec(with("grid", json!({"ppo.lr": 0.1}))).unwrap_err();
        assert!(error.starts_with("grid.ppo.lr: invalid type"), "{error}");
        let error = spec(with("seeds", json!([-1]))).unwrap_err();
        assert!(error.starts_with("seeds[0]: invalid value"), "{error}");
    }

    #[test]
    fn bad_values_are_named() {
        let cases = [
            (
                with("grid", json!({"ppo.lr": []})),
                "grid.ppo.lr: needs at least one value",
            ),
            (
                with("grid", json!({"ppo.lr": [1, 1]})),
                "grid.ppo.lr: 1 is listed twice",
            ),
            (with("seeds", json!([])), "seeds: needs at least one seed"),
            (with("seeds", json!([3, 3])), "seeds: 3 is listed twice"),
            (with("bases", json!([])), "bases: needs at least one"),
            (
                with("grid", json!({"run.seed": [1]})),
                "grid.run.seed: seeds are set by `seeds`",
            ),
            (
                with("grid", json!({"ppo..lr": [1]})),
                "not a dotted config path",
            ),
            (
                with("grid", json!({"policy": [{}], "policy.hidden": [1]})),
                "grid.policy: overlaps grid.policy.hidden",
            ),
            (
                with(
                    "random",
                    json!({"draws": 3, "seed": 0, "keys": {"ppo.lr": [1, 2]}}),
                ),
                "random.draws: 3 distinct draws asked for, but random.keys has only 2 points",
            ),
            (
                with("random", json!({"draws": 0, "seed": 0, "keys": {}})),
                "random.draws: must be at least 1",
            ),
            (
                with("slurm", json!({"time": "2 hours"})),
                "slurm.time: expected a Slurm time",
            ),
            (
                with("slurm", json!({"mem": "4GB"})),
                "slurm.mem: expected a size",
            ),
            (
                with("slurm", json!({"max_parallel": 0})),
                "slurm.max_parallel",
            ),
            (with("name", json!("a/b")), "name: must be"),
        ];
        for (value, needle) in cases {
            let error = spec(value.clone()).unwrap_err();
            assert!(error.contains(needle), "{value}: {error}");
        }
        let mut both = with("grid", json!({"ppo.lr": [1]}));
        both["random"] = json!({"draws": 1, "seed": 0, "keys": {"ppo.lr": [1]}});
        assert!(spec(both).unwrap_err().contains("not both"));
        let mut overlap = with("grid", json!({"ppo.lr": [1]}));
        overlap["set"] = json!({"ppo.lr": 2});
        assert!(spec(overlap).unwrap_err().contains("either fixed or swept"));
    }

    #[test]
    fn slurm_formats() {
        for ok in ["90", "30:00", "02:00:00", "1-12", "1-12:00", "2-00:00:00"] {
            assert!(is_slurm_time(ok), "{ok}");
        }
        for bad in ["", "1-", "a", "1:2:3:4", "-1", "1h"] {
            assert!(!is_slurm_time(bad), "{bad}");
        }
        for ok in ["4G", "500M", "1024", "1T"] {
            assert!(is_slurm_memory(ok), "{ok}");
        }
        for bad in ["", "G", "4GB", "4.5G", "-1G"] {
            assert!(!is_slurm_memory(bad), "{bad}");
        }
    }
}
