//! `coordigraph train`, `train --resume` and `eval` end to end at small scale, through the binary.

use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_coordigraph");

fn coordigraph(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run coordigraph")
}

fn ok(output: &Output) -> String {
    let (stdout, stderr) = (
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr),
    );
    assert!(
        output.status.success(),
        "failed:\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );
    stdout.into_owned()
}

/// Four iterations of 1024 steps on Hopper, evaluation every 2, a checkpoint every iteration.
const SMALL: [&str; 12] = [
    "--set",
    "ppo.total_steps=4096",
    "--set",
    "ppo.num_envs=2",
    "--set",
    "ppo.num_steps=512",
    "--set",
    "run.eval_every=2",
    "--set",
    "run.eval_episodes=2",
    "--set",
    "run.checkpoint_every=1",
];

/// `train --config configs/mlp/hopper.json --out OUT` at the small size, plus `extra`: the run machinery, with
/// the cheapest policy.
fn small_train(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "train",
        "--config",
        "configs/mlp/hopper.json",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(SMALL);
    args.extend(extra);
    coordigraph(&args)
}

fn train(out: &Path, extra: &[&str]) -> String {
    let mut args = vec!["--set", "run.final_eval_episodes=2"];
    args.extend(extra);
    ok(&small_train(out, &args))
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

#[test]
fn a_run_directory_holds_everything_and_metrics_do_not_depend_on_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let (one, two) = (tmp.path().join("one"), tmp.path().join("two"));
    let stdout = train(&one, &["--set", "run.threads=1"]);
    assert!(stdout.contains("final return"), "{stdout}");
    train(&two, &["--set", "run.threads=2"]);
    for file in [
        "config.json",
        "command.json",
        "build.json",
        "metrics.csv",
        "metrics.mcap",
        "summary.json",
    ] {
        assert!(one.join(file).is_file(), "missing {file}");
    }
    assert!(one.join("checkpoints/latest.ckpt").is_file());
    let build = read(&one.join("build.json"));
    assert!(
        build.contains("2.2.2") && build.contains("git_commit"),
        "{build}"
    );
    let metrics = read(&one.join("metrics.csv"));
    assert_eq!(
        metrics.lines().count(),
        5,
        "header + 4 iterations:\n{metrics}"
    );
    assert!(metrics.lines().next().unwrap().contains("policy_loss"));
    assert_eq!(
        metrics,
        read(&two.join("metrics.csv")),
        "metrics.csv must not depend on the thread count"
    );

    let eval = ok(&coordigraph(&[
        "eval",
        "--run",
        one.to_str().unwrap(),
        "--episodes",
        "3",
        "--deterministic",
    ]));
    assert_eq!(
        eval.lines().filter(|l| l.starts_with("episode")).count(),
        3,
        "{eval}"
    );
    assert!(eval.contains("deterministic"), "{eval}");
}

#[test]
fn a_crashed_run_resumes_to_the_same_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let full = tmp.path().join("full");
    train(&full, &[]);
    // The same run, "crashed" after its second checkpoint: later checkpoints and the summary never written.
    let crashed = tmp.path().join("crashed");
    train(&crashed, &[]);
    for name in [
        "checkpoints/latest.ckpt",
        "checkpoints/iter-4.ckpt",
        "checkpoints/iter-3.ckpt",
        "summary.json",
    ] {
        std::fs::remove_file(crashed.join(name)).unwrap();
    }
    let stdout = ok(&coordigraph(&[
        "train",
        "--resume",
        crashed.to_str().unwrap(),
    ]));
    assert!(stdout.contains("4 iterations"), "{stdout}");
    assert_eq!(
        read(&crashed.join("metrics.csv")),
        read(&full.join("metrics.csv"))
    );
    let summary = |dir: &Path| -> serde_json::Value {
        serde_json::from_str(&read(&dir.join("summary.json"))).unwrap()
    };
    assert_eq!(
        summary(&crashed)["final_returns"],
        summary(&full)["final_returns"]
    );
}

/// `metrics.csv` as a binary with other metrics would have written it: without the column `dropped` and with one
/// more, `retired` (valued 1.0), at the end.
fn as_if_logged_by_another_binary(metrics: &str, dropped: &str) -> String {
    let mut lines = metrics
        .lines()
        .map(|line| line.split(',').collect::<Vec<_>>());
    let header = lines.next().unwrap();
    let at = header.iter().position(|&key| key == dropped).unwrap();
    let mut text = String::new();
    for (index, mut fields) in std::iter::once(header).chain(lines).enumerate() {
        fields.remove(at);
        fields.push(if index == 0 { "retired" } else { "1.0" });
        text.push_str(&fields.join(","));
        text.push('\n');
    }
    text
}

#[test]
fn a_run_resumed_by_a_binary_with_other_metrics_goes_on_in_the_same_file() {
    let tmp = tempfile::tempdir().unwrap();
    let full = tmp.path().join("full");
    train(&full, &[]);
    // Crashed after its second checkpoint, by a binary that did not log `episodes` and logged `retired`.
    let older = tmp.path().join("older");
    train(&older, &[]);
    for name in [
        "checkpoints/latest.ckpt",
        "checkpoints/iter-4.ckpt",
        "checkpoints/iter-3.ckpt",
        "summary.json",
    ] {
        std::fs::remove_file(older.join(name)).unwrap();
    }
    let metrics = older.join("metrics.csv");
    std::fs::write(
        &metrics,
        as_if_logged_by_another_binary(&read(&metrics), "episodes"),
    )
    .unwrap();
    ok(&coordigraph(&[
        "train",
        "--resume",
        older.to_str().unwrap(),
    ]));

    // `episodes` is back in its place, empty in the two rows kept; `retired` is empty in the rows after them.
    let full_metrics = read(&full.join("metrics.csv"));
    let mut lines = full_metrics.lines();
    let header = lines.next().unwrap();
    let episodes = header.split(',').position(|key| key == "episodes").unwrap();
    let mut expected = format!("{header},retired\n");
    for line in lines {
        let mut fields: Vec<&str> = line.split(',').collect();
        let kept = fields[0].parse::<u64>().unwrap() <= 2;
        if kept {
            fields[episodes] = "";
        }
        expected.push_str(&format!(
            "{},{}\n",
            fields.join(","),
            if kept { "1.0" } else { "" }
        ));
    }
    assert_eq!(read(&metrics), expected);
    assert!(!older.join("metrics.csv.tmp").exists());
    assert!(read(&older.join("summary.json")).contains("final_returns"));
}

#[test]
fn config_errors_never_start_a_run() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("never");
    let cases: [(&[&str], &str); 4] = [
        (&["--set", "ppo.gamm=0.9"], "ppo.gamm"),
        (&["--set", "ppo.gamma=1.5"], "ppo.gamma"),
        (&["--set", "env.name=cheetah"], "cheetah"),
        (&["--set", "policy.kind=transformer"], "transformer"),
    ];
    for (extra, needle) in cases {
        let output = small_train(&out, extra);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{extra:?} should fail");
        assert!(
            stderr.contains(needle),
            "{extra:?}: error should name {needle}: {stderr}"
        );
        assert!(!out.exists(), "{extra:?}: a run directory was created");
    }
    let missing = coordigraph(&["train", "--config", "configs/nope.json"]);
    assert!(String::from_utf8_lossy(&missing.stderr).contains("configs/nope.json"));
}

#[test]
fn a_diverging_run_stops_with_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("nan");
    let output = small_train(
        &out,
        &[
            "--set",
            "ppo.lr=1e38",
            "--set",
            "ppo.lr_schedule=\"constant\"",
        ],
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !output.status.success(),
        "a run with lr 1e38 must not finish: {stderr}"
    );
    assert!(stderr.contains("non-finite"), "{stderr}");
    assert!(stderr.contains("last good checkpoint"), "{stderr}");
    // Whatever checkpoint exists is a good one: it loads and evaluates.
    if out.join("checkpoints/latest.ckpt").exists() {
        ok(&coordigraph(&[
            "eval",
            "--run",
            out.to_str().unwrap(),
            "--episodes",
            "1",
        ]));
    }
}

/// Waits until `done()` holds, failing after `seconds`.
fn wait_for(what: &str, seconds: u64, mut done: impl FnMut() -> bool) {
    let start = std::time::Instant::now();
    while !done() {
        assert!(
            start.elapsed() < std::time::Duration::from_secs(seconds),
            "timed out waiting for {what}"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

fn metrics_rows(run: &Path) -> usize {
    std::fs::read_to_string(run.join("metrics.csv"))
        .map_or(0, |text| text.lines().count().saturating_sub(1))
}

/// Kills the child when dropped, so a failing assertion never leaves a training process behind.
struct Reaped(std::process::Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A budget no test waits for, on one thread, 1024 steps an iteration.
const LONG: [&str; 10] = [
    "--set",
    "ppo.total_steps=100000000",
    "--set",
    "ppo.num_envs=2",
    "--set",
    "ppo.num_steps=512",
    "--set",
    "run.threads=1",
    "--set",
    "run.checkpoint_every=1",
];

fn spawn(args: &[&str]) -> Reaped {
    Reaped(
        Command::new(BIN)
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("spawn coordigraph"),
    )
}

#[test]
fn a_live_run_is_refused_to_a_second_process_at_once_and_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let out = run.to_str().unwrap();
    let mut args = vec!["train", "--config", "configs/mlp/hopper.json", "--out", out];
    args.extend(LONG);
    let mut live = spawn(&args);
    wait_for("the run to log its first iteration", 120, || {
        metrics_rows(&run) >= 1
    });
    let before = std::fs::read_dir(&run).unwrap().count();

    for args in [
        vec!["train", "--resume", out],
        vec!["train", "--config", "configs/mlp/hopper.json", "--out", out],
    ] {
        let start = std::time::Instant::now();
        let output = coordigraph(&args);
        let seconds = start.elapsed().as_secs_f64();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{args:?} must be refused");
        assert!(
            stderr.contains("is in use by another process") && stderr.contains("run.lock"),
            "{args:?}: {stderr}"
        );
        assert!(seconds < 10.0, "{args:?} took {seconds:.1} s to be refused");
    }

    // The live run is undisturbed: still training, still logging, and nothing of the refused processes is there.
    assert!(
        live.0.try_wait().unwrap().is_none(),
        "the live run still trains"
    );
    let rows = metrics_rows(&run);
    wait_for("the live run to log another iteration", 120, || {
        metrics_rows(&run) > rows
    });
    assert!(
        !run.join("resumes.jsonl").exists(),
        "the refused resume recorded nothing"
    );
    assert_eq!(std::fs::read_dir(&run).unwrap().count(), before);

    // Once the holder is gone (killed, so it released nothing itself) the run can be resumed.
    drop(live);
    let _resumed = spawn(&["train", "--resume", out]);
    wait_for("the resume to start", 60, || {
        run.join("resumes.jsonl").is_file()
    });
}
