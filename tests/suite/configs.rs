//! Every config shipped under `configs/` loads and validates, and the MLP set covers the paper's agents.

use std::path::{Path, PathBuf};

use coordigraph::envs::PAPER_ENVS;
use coordigraph::run::TrainConfig;

/// Folders of sweep files: the Table 1 sweeps and the paper's studies.
const SWEEP_FOLDERS: [&str; 2] = ["sweeps", "studies"];

fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs")
}

fn json_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            // Sweep files are not training configs; `every_sweep_file_loads_and_validates` checks them.
            if path
                .file_name()
                .is_some_and(|name| !SWEEP_FOLDERS.contains(&name.to_str().unwrap()))
            {
                json_files(&path, out);
            }
        } else if path.extension().is_some_and(|ext| ext == "json") {
            out.push(path);
        }
    }
}

#[test]
fn every_sweep_file_loads_and_validates() {
    let mut files = Vec::new();
    for folder in SWEEP_FOLDERS {
        for entry in std::fs::read_dir(configs_dir().join(folder)).unwrap() {
            files.push(entry.unwrap().path());
        }
    }
    for expected in [
        "table1.json",
        "table1-sample.json",
        "subequivariance.json",
        "directionality.json",
    ] {
        assert!(
            files.iter().any(|f| f.ends_with(expected)),
            "{expected} not among {files:?}"
        );
    }
    for file in files {
        let sweep = coordigraph::sweep::spec::SweepFile::load(&file)
            .unwrap_or_else(|e| panic!("{}: {e:#}", file.display()));
        for base in sweep.base_paths() {
            TrainConfig::from_file(&base, &[])
                .unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        }
        // Expanding the plan applies `set` and the grid to every base and checks each run's config; the full
        // Table 1 grid (tens of thousands of runs) is left to its sample.
        let points: usize = sweep
            .spec
            .grid
            .iter()
            .flatten()
            .map(|(_, v)| v.len())
            .product();
        if points <= 1000 {
            let plan = coordigraph::sweep::plan::SweepPlan::from_file(&sweep)
                .unwrap_or_else(|e| panic!("{}: {e:#}", file.display()));
            assert!(!plan.runs.is_empty(), "{}", file.display());
        }
    }
}

#[test]
fn every_config_loads_and_validates() {
    let mut files = Vec::new();
    json_files(&configs_dir(), &mut files);
    assert!(files.len() >= 8, "{files:?}");
    for file in files {
        let config = TrainConfig::from_file(&file, &[]).unwrap_or_else(|e| panic!("{e}"));
        // The resolved form reloads to the same config, as a run's config.json must.
        let resolved = serde_json::from_str(&config.to_json_pretty()).unwrap();
        assert_eq!(
            TrainConfig::from_value(resolved, &[]).unwrap(),
            config,
            "{}",
            file.display()
        );
    }
}

/// The fair comparison's settings (docs/results.md, "The settings"): per agent one PPO section for the three
/// models, CleanRL's with early stopping at an epoch KL of 0.02, and both graph policies with a critic of their own.
#[test]
fn every_agent_has_one_ppo_section_for_its_three_models() {
    for env in PAPER_ENVS {
        let mlp =
            TrainConfig::from_file(configs_dir().join(format!("mlp/{env}.json")), &[]).unwrap();
        assert_eq!(mlp.env.name, env);
        assert_eq!(mlp.policy.kind(), "mlp");
        assert_eq!(mlp.ppo.batch_size(), 2048, "{env}");
        assert_eq!(mlp.ppo.num_minibatches, 32, "{env}");
        assert_eq!(mlp.ppo.update_epochs, 10, "{env}");
        assert_eq!(mlp.ppo.total_steps, 1_000_000, "{env}");
        assert_eq!(mlp.ppo.lr, 3e-4, "{env}");
        assert_eq!(mlp.ppo.target_kl, Some(0.02), "{env}");
        for kind in ["nervenet", "coordigraph"] {
            let file = configs_dir().join(format!("{kind}/{env}.json"));
            let config = TrainConfig::from_file(&file, &[]).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(config.env.name, env);
            assert_eq!(config.policy.kind(), kind);
            assert_eq!(config.ppo, mlp.ppo, "{}", file.display());
            let policy: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
            assert_eq!(policy["policy"]["critic"], "separate", "{}", file.display());
        }
    }
}

/// The main job (`./run.sh`): CoordiGraph on Hopper at the benchmark graph size, 300k steps.
#[test]
fn the_default_config_is_coordigraph_on_hopper_at_the_benchmark_size() {
    let dir = configs_dir();
    let default = TrainConfig::from_file(dir.join("default.json"), &[]).unwrap();
    let overrides: Vec<String> = [
        "policy.hidden=64",
        "policy.node_hidden=32",
        "policy.network=[64,64]",
        "policy.propagation_steps=4",
        "policy.matrix_embedding=16",
        "ppo.total_steps=300000",
        "run.eval_every=25",
    ]
    .map(String::from)
    .to_vec();
    let hopper = TrainConfig::from_file(dir.join("coordigraph/hopper.json"), &overrides).unwrap();
    assert_eq!(default, hopper);
}

/// Every recorded run's config.json (results/) reads back and re-serialises to itself: a key added since takes a
/// default that leaves it out, so the config hash of older runs, which `train --resume` checks, is unchanged.
#[test]
fn recorded_configs_re_serialise_unchanged() {
    let mut files = Vec::new();
    json_files(&configs_dir().join("../results"), &mut files);
    let configs: Vec<_> = files
        .into_iter()
        .filter(|p| p.file_name().is_some_and(|n| n == "config.json"))
        .collect();
    assert!(
        configs.len() > 50,
        "found only {} recorded configs",
        configs.len()
    );
    for path in configs {
        let text = std::fs::read_to_string(&path).unwrap();
        let value: serde_json::Value = serde_json::from_str(&text).unwrap();
        // Read as recorded, not validated: older records may hold settings a newer build refuses.
        let config: TrainConfig = serde_json::from_value(value.clone())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(
            serde_json::to_value(&config).unwrap(),
            value,
            "{} re-serialises differently",
            path.display()
        );
    }
}
