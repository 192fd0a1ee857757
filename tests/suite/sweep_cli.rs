//! `coordigraph sweep` on the local backend, end to end at tiny scale: planning, parallel runs within the core
//! budget, status, best settings, the table of a sweep, and resuming a killed sweep.

use crate::sweep_common;

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::json;
use sweep_common::*;

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

#[test]
fn a_dry_run_lists_the_runs_and_the_slurm_script_states_the_resources() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tiny_sweep(
        tmp.path(),
        2,
        json!({"grid": {"ppo.lr": [0.0003, 0.001], "policy.actor_hidden": [[32, 32]]}}),
    );
    let out = tmp.path().join("out");
    let args = [
        "sweep",
        "--config",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--dry-run",
    ];
    let stdout = ok(&coordigraph(&args));
    assert!(stdout.contains("sweep tiny: 4 runs"), "{stdout}");
    for name in [
        "hopper-mlp-actor_hidden=32x32,lr=0.0003-s0",
        "hopper-mlp-actor_hidden=32x32,lr=0.0003-s1",
        "hopper-mlp-actor_hidden=32x32,lr=0.001-s0",
        "hopper-mlp-actor_hidden=32x32,lr=0.001-s1",
    ] {
        assert!(stdout.contains(name), "{name} missing:\n{stdout}");
    }
    assert!(!out.exists(), "a dry run writes nothing");

    let mut slurm_args = args.to_vec();
    slurm_args.extend(["--backend", "slurm"]);
    let script = ok(&coordigraph(&slurm_args));
    for line in [
        "#SBATCH --array=0-3\n",
        "#SBATCH --cpus-per-task=1\n",
        "#SBATCH --time=00:10:00\n",
        "#SBATCH --mem=1G\n",
        "runs=(0 1 2 3)\n",
        "sweep run-one",
    ] {
        assert!(script.contains(line), "{line:?} missing:\n{script}");
    }
    assert!(script.starts_with("#!/bin/bash\n"), "{script}");
    assert!(!out.exists(), "a dry run submits nothing");

    // Slurm cannot size a task for "every core".
    let file = tiny_sweep(
        tmp.path(),
        2,
        json!({"set": {"ppo.total_steps": 2048, "run.threads": 0}}),
    );
    let stderr = fails(&coordigraph(&[
        "sweep",
        "--config",
        file.to_str().unwrap(),
        "--backend",
        "slurm",
        "--dry-run",
    ]));
    assert!(stderr.contains("run.threads 0"), "{stderr}");
}

#[test]
fn bad_sweep_files_and_budgets_are_refused_before_anything_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let run = |file: &Path, extra: &[&str]| {
        let mut args = vec![
            "sweep",
            "--config",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        fails(&coordigraph(&args))
    };
    let cases = [
        (
            json!({"grid": {"ppo.lr": [0.1, 0.1]}}),
            "grid.ppo.lr: 0.1 is listed twice",
        ),
        (json!({"grd": {}}), "grd: unknown field"),
        (
            json!({"grid": {"ppo.gamma": [0.9, 1.5]}}),
            "ppo.gamma: must be in (0, 1], got 1.5",
        ),
        (
            json!({"grid": {"ppo.gamm": [0.9]}}),
            "ppo.gamm: unknown field",
        ),
        (json!({"bases": ["nope.json"]}), "bases[0]: cannot read"),
    ];
    for (extra, needle) in cases {
        let file = tiny_sweep(tmp.path(), 2, extra.clone());
        let stderr = run(&file, &[]);
        assert!(
            stderr.contains(needle),
            "{extra}: expected {needle:?} in\n{stderr}"
        );
    }
    let file = tiny_sweep(tmp.path(), 2, json!({}));
    let too_many = (cores() + 1).to_string();
    let stderr = run(&file, &["--jobs", &too_many]);
    assert!(
        stderr.contains(&format!("--jobs {too_many} × run.threads 1")),
        "{stderr}"
    );
    assert!(!out.exists(), "nothing may be written for a refused sweep");
}

/// Waits until `done()` holds, failing after `seconds`.
fn wait_for(what: &str, seconds: u64, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(
            start.elapsed() < Duration::from_secs(seconds),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn metrics_rows(run: &Path) -> usize {
    std::fs::read_to_string(run.join("metrics.csv"))
        .map_or(0, |t| t.lines().count().saturating_sub(1))
}

#[test]
fn a_sweep_runs_reports_and_resumes_after_being_killed() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tiny_sweep(tmp.path(), 6, json!({}));
    let out = tmp.path().join("out");
    let args = [
        "sweep",
        "--config",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "1",
    ];
    let first = out.join("runs/hopper-mlp-s0");
    let second = out.join("runs/hopper-mlp-s1");

    // Kill the whole sweep (driver and worker) while the first run is halfway.
    let mut child = command(&args)
        .process_group(0)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    wait_for("the first run's third iteration", 300, || {
        metrics_rows(&first) >= 3
    });
    let group = format!("-{}", child.id());
    let killed = std::process::Command::new("kill")
        .args(["-KILL", "--", &group])
        .status()
        .unwrap();
    assert!(killed.success());
    child.wait().unwrap();
    assert!(
        !first.join("summary.json").exists(),
        "the run was killed before it finished"
    );

    // The worker dies with the group; its lock goes with it, a moment after the driver is reaped.
    let mut status = String::new();
    wait_for("the killed worker to release its lock", 30, || {
        status = ok(&coordigraph(&["sweep", "status", out.to_str().unwrap()]));
        !status.contains("1 training")
    });
    assert!(
        status.contains("0 finished, 0 training, 1 stopped, 1 not started"),
        "{status}"
    );

    // Resumed: the first run continues from its checkpoint, the second starts.
    let stdout = ok(&coordigraph(&args));
    assert!(stdout.contains("0 finished before, 2 to train"), "{stdout}");
    assert!(
        first.join("resumes.jsonl").is_file(),
        "the first run was resumed, not restarted"
    );
    assert!(!second.join("resumes.jsonl").exists());
    assert_eq!(metrics_rows(&first), 6);
    assert!(
        stdout.contains("best settings per agent; criterion: highest mean over seeds"),
        "{stdout}"
    );
    assert!(
        stdout.contains("hopper mlp: (base config only)"),
        "{stdout}"
    );

    // The resumed run equals an uninterrupted one.
    let fresh = tmp.path().join("fresh");
    ok(&coordigraph(&[
        "sweep",
        "--config",
        file.to_str().unwrap(),
        "--out",
        fresh.to_str().unwrap(),
    ]));
    assert_eq!(
        read(&first.join("metrics.csv")),
        read(&fresh.join("runs/hopper-mlp-s0/metrics.csv"))
    );

    // Finished runs are skipped; status, best and table read the sweep.
    let again = ok(&coordigraph(&args));
    assert!(again.contains("2 finished before, 0 to train"), "{again}");
    let status = ok(&coordigraph(&["sweep", "status", out.to_str().unwrap()]));
    assert!(status.contains("2 runs: 2 finished"), "{status}");
    assert!(
        status.contains("6/6") && status.contains("6144/6144"),
        "{status}"
    );
    let best: serde_json::Value = serde_json::from_str(&ok(&coordigraph(&[
        "sweep",
        "best",
        out.to_str().unwrap(),
        "--json",
    ])))
    .unwrap();
    let agent = &best["agents"][0];
    assert_eq!(agent["env"], "hopper");
    assert_eq!(agent["ranked"][0]["returns"].as_array().unwrap().len(), 2);
    let table = ok(&coordigraph(&["table", out.to_str().unwrap()]));
    assert!(
        table.contains("| MLP run 2 |") && table.contains("(s1)"),
        "{table}"
    );
}

#[test]
fn best_ranks_complete_settings_by_mean_over_seeds() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tiny_sweep(
        tmp.path(),
        4,
        json!({"grid": {"ppo.lr": [1e-9, 0.001]}, "seeds": [0]}),
    );
    let out = tmp.path().join("out");
    let stdout = ok(&coordigraph(&[
        "sweep",
        "--config",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    let reward = |name: &str| -> f64 {
        let summary: serde_json::Value =
            serde_json::from_str(&read(&out.join("runs").join(name).join("summary.json"))).unwrap();
        summary["final_return_mean"].as_f64().unwrap()
    };
    let (tiny, large) = (
        reward("hopper-mlp-lr=1e_9-s0"),
        reward("hopper-mlp-lr=0.001-s0"),
    );
    assert_ne!(
        tiny, large,
        "the two settings must differ for the ranking to show anything"
    );
    let (best, runner_up, best_name) = if large > tiny {
        ("0.001", "1e-9", "hopper-mlp-lr=0.001-s0")
    } else {
        ("1e-9", "0.001", "hopper-mlp-lr=1e_9-s0")
    };
    assert!(
        stdout.contains(&format!("hopper mlp: ppo.lr={best} from")),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("runner-up: ppo.lr={runner_up}:")),
        "{stdout}"
    );
    assert!(stdout.contains(&format!("runs/{best_name}\n")), "{stdout}");
    // A setting with a seed missing is not ranked.
    std::fs::remove_file(out.join("runs").join(best_name).join("summary.json")).unwrap();
    let best_now = ok(&coordigraph(&["sweep", "best", out.to_str().unwrap()]));
    assert!(
        best_now.contains(&format!("hopper mlp: ppo.lr={runner_up} from"))
            && best_now.contains("(1 of 2 settings complete)"),
        "{best_now}"
    );
    let table = coordigraph(&["table", out.to_str().unwrap()]);
    let table_stderr = String::from_utf8_lossy(&table.stderr);
    assert!(
        table_stderr.contains("1 of 2 runs not finished, left out"),
        "{table_stderr}"
    );
}
