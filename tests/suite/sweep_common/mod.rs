//! Helpers of the sweep tests: running the binary and writing tiny sweep files.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub const BIN: &str = env!("CARGO_BIN_EXE_coordigraph");

pub fn repo(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(relative)
}

pub fn coordigraph(args: &[&str]) -> Output {
    command(args).output().expect("run coordigraph")
}

/// README.md and the Markdown files in docs/, relative to the repository root, sorted.
pub fn documents() -> Vec<String> {
    let mut files = vec!["README.md".to_string()];
    for entry in std::fs::read_dir(repo("docs")).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        if name.ends_with(".md") {
            files.push(format!("docs/{name}"));
        }
    }
    files.sort();
    files
}

/// Runs a command as a reader pasting it from the docs would: through bash from the repository root (its globs and
/// braces expanded), a leading `coordigraph` being the binary under test.
pub fn shell(command: &str) -> Output {
    let script = match command.strip_prefix("coordigraph ") {
        Some(args) => format!("\"$COORDIGRAPH_BIN\" {args}"),
        None => command.to_string(),
    };
    Command::new("bash")
        .arg("-c")
        .arg(&script)
        .env("COORDIGRAPH_BIN", BIN)
        .current_dir(repo(""))
        .output()
        .expect("run bash")
}

pub fn command(args: &[&str]) -> Command {
    let mut command = Command::new(BIN);
    command.args(args).current_dir(env!("CARGO_MANIFEST_DIR"));
    command
}

/// Stdout of a command that must succeed (both streams shown when it does not).
pub fn ok(output: &Output) -> String {
    let (stdout, stderr) = (
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr),
    );
    assert!(
        output.status.success(),
        "failed ({}):\nstdout:\n{stdout}\nstderr:\n{stderr}",
        output.status
    );
    stdout.into_owned()
}

/// Stderr of a command that must fail.
pub fn fails(output: &Output) -> String {
    assert!(
        !output.status.success(),
        "should have failed:\nstdout:\n{}",
        String::from_utf8_lossy(&output.stdout)
    );
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// A sweep of MLP runs on Hopper: `iterations` of 2 × 512 steps each, one thread, a checkpoint every iteration,
/// plus `extra` top-level keys (e.g. a grid).
pub fn tiny_sweep(dir: &Path, iterations: u64, extra: serde_json::Value) -> PathBuf {
    let mut sweep = serde_json::json!({
        "name": "tiny",
        "bases": [repo("configs/mlp/hopper.json")],
        "set": {
            "ppo.total_steps": iterations * 1024,
            "ppo.num_envs": 2,
            "ppo.num_steps": 512,
            "run.threads": 1,
            "run.eval_every": 2,
            "run.eval_episodes": 2,
            "run.final_eval_episodes": 2,
            "run.checkpoint_every": 1
        },
        "seeds": [0, 1],
        "slurm": {"time": "00:10:00", "mem": "1G"}
    });
    for (key, value) in extra.as_object().expect("extra keys are an object") {
        sweep[key] = value.clone();
    }
    let path = dir.join("tiny-sweep.json");
    std::fs::write(&path, serde_json::to_string_pretty(&sweep).unwrap()).unwrap();
    path
}

pub fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}
