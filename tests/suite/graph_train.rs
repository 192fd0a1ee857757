//! Both graph policies train through PPO from their shipped configs on all seven agents, and their checkpoints
//! evaluate: one tiny iteration each (the policies keep their configured sizes; only the PPO batch shrinks).

use crate::common;

use std::process::Command;

use common::TINY_TRAINING;

const BIN: &str = env!("CARGO_BIN_EXE_coordigraph");
const ENVS: [&str; 7] = [
    "hopper",
    "walker2d",
    "half_cheetah",
    "humanoid",
    "centipede_four",
    "centipede_six",
    "centipede_ten",
];

fn train(kind: &str, env: &str, dir: &std::path::Path) -> serde_json::Value {
    let config = format!("configs/{kind}/{env}.json");
    let output = Command::new(BIN)
        .args(["train", "--config", &config, "--out", dir.to_str().unwrap()])
        .args(TINY_TRAINING)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run coordigraph");
    assert!(
        output.status.success(),
        "{config}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&summary).expect("summary parses")
}

#[test]
fn nervenet_and_coordigraph_train_on_every_agent_from_their_configs() {
    let tmp = tempfile::tempdir().unwrap();
    for kind in ["nervenet", "coordigraph"] {
        for env in ENVS {
            let summary = train(kind, env, &tmp.path().join(format!("{kind}-{env}")));
            assert_eq!(summary["policy"], kind);
            assert_eq!(summary["env"], env);
            assert_eq!(summary["global_step"], 32);
            let mean = summary["final_return_mean"].as_f64().unwrap();
            assert!(mean.is_finite(), "{kind} on {env}: {mean}");
        }
    }
}

#[test]
fn a_graph_run_evaluates_from_its_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    train("coordigraph", "centipede_four", &dir);
    let output = Command::new(BIN)
        .args(["eval", "--run", dir.to_str().unwrap(), "--episodes", "1"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run coordigraph");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
}
