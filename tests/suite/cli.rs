//! The `coordigraph` binary: `envs`, `replay` (against the hopper parity fixture), `rollout`, `gen centipede`, and
//! the exit status and stderr text of bad invocations. Every run uses a scratch working directory, so the binary
//! must find its models without the repository around it.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{assert_close, floats, parity_fixture, repo_path, rows};
use serde_json::{json, Value};

use common::{cli_fails as fails, cli_ok as ok, CliRun as Run};

fn path_str(path: &Path) -> &str {
    path.to_str().expect("UTF-8 temp path")
}

/// Runs `args`, reads one line of stdout, then closes the pipe (as `| head -1` does) and waits for the exit.
/// The run's `stdout` is that line.
fn read_one_line_then_close(args: &[&str]) -> Run {
    use std::io::{BufRead, BufReader, Read};
    use std::process::Stdio;

    let cwd = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_coordigraph"))
        .args(args)
        .current_dir(cwd.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run the coordigraph binary");
    let mut line = String::new();
    {
        let mut stdout = BufReader::new(child.stdout.take().unwrap());
        stdout.read_line(&mut line).unwrap();
        // Dropping the reader closes the read end: the child's next write fails with EPIPE.
    }
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    let status = child.wait().unwrap();
    Run {
        success: status.success(),
        stdout: line,
        stderr,
    }
}

/// A run whose reader closed stdout early: no panic, exit status 0, nothing on stderr.
fn assert_closed_stdout_is_success(args: &[&str], run: &Run) {
    assert!(
        !run.stderr.contains("panicked"),
        "coordigraph {:?}: a closed stdout panicked:\n{}",
        &args[..2],
        run.stderr
    );
    assert!(
        run.success,
        "coordigraph {:?}: a closed stdout is the reader having seen enough, not a failure:\n{}",
        &args[..2],
        run.stderr
    );
    assert!(run.stderr.is_empty(), "{}", run.stderr);
}

const ENVS: [(&str, usize, usize, &str); 7] = [
    ("hopper", 11, 3, "0.008"),
    ("walker2d", 17, 6, "0.008"),
    ("half_cheetah", 17, 6, "0.050"),
    ("humanoid", 376, 17, "0.015"),
    ("centipede_four", 97, 10, "0.050"),
    ("centipede_six", 139, 16, "0.050"),
    ("centipede_ten", 223, 28, "0.050"),
];

#[test]
fn envs_lists_the_seven_agents_with_their_sizes() {
    let run = ok(&["envs"]);
    let lines: Vec<&str> = run.stdout.lines().collect();
    assert_eq!(
        lines.len(),
        1 + 7,
        "a header and seven rows:\n{}",
        run.stdout
    );
    let header: Vec<&str> = lines[0].split_whitespace().collect();
    assert_eq!(header, ["name", "obs", "action", "dt", "model"]);
    for (line, (name, obs, action, dt)) in lines[1..].iter().zip(ENVS) {
        let fields: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(
            fields,
            [
                name,
                &obs.to_string(),
                &action.to_string(),
                dt,
                &format!("models/{name}.xml")
            ],
            "row {line:?}"
        );
    }

    let run = ok(&["envs", "--json", "--centipedes", "8"]);
    let rows: Vec<Value> = run
        .stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l:?}: {e}")))
        .collect();
    assert_eq!(rows.len(), 8, "{}", run.stdout);
    for (row, (name, obs, action, _)) in rows.iter().zip(ENVS) {
        assert_eq!(row["name"], name);
        assert_eq!(row["obs_dim"], obs);
        assert_eq!(row["action_dim"], action);
        assert_eq!(row["max_episode_steps"], 1000);
    }
    // CentipedeEight: 8 hips + 8 ankles + 2 × 3 body joints; qpos[2..] 27 + qvel 28 + 6 × 21 bodies.
    assert_eq!(rows[7]["name"], "centipede_8");
    assert_eq!(rows[7]["action_dim"], 22);
    assert_eq!(rows[7]["obs_dim"], 27 + 28 + 6 * 21);
    assert_eq!(rows[7]["frame_skip"], 5);
}

#[test]
fn envs_json_into_a_closed_pipe_exits_cleanly() {
    // Far more output than a pipe holds (64 KiB): whatever the timing, the child writes after the reader is gone.
    let centipedes = vec!["4"; 1000].join(",");
    let args = ["envs", "--json", "--centipedes", &centipedes];
    let run = read_one_line_then_close(&args);
    let first: Value = serde_json::from_str(&run.stdout).expect("the first line is JSON");
    assert_eq!(first["name"], "hopper", "{}", run.stdout);
    assert_closed_stdout_is_success(&args, &run);
}

/// Writes hopper fixture case 0's initial state and first `steps` actions; returns (init, actions, case).
fn hopper_case(dir: &Path, steps: usize) -> (PathBuf, PathBuf, Value) {
    let fixture = parity_fixture("hopper");
    let case = fixture["cases"][0].clone();
    let init = dir.join("init.json");
    std::fs::write(
        &init,
        json!({"qpos": case["qpos"], "qvel": case["qvel"]}).to_string(),
    )
    .unwrap();
    let actions = dir.join("actions.jsonl");
    let lines: Vec<String> = rows(&case["actions"])[..steps]
        .iter()
        .map(|a| serde_json::to_string(a).unwrap())
        .collect();
    std::fs::write(&actions, lines.join("\n") + "\n").unwrap();
    (init, actions, case)
}

#[test]
fn replay_reproduces_the_hopper_fixture() {
    let dir = tempfile::tempdir().unwrap();
    let (init, actions, case) = hopper_case(dir.path(), 20);
    let run = ok(&[
        "replay",
        "--env",
        "hopper",
        "--init",
        path_str(&init),
        "--actions",
        path_str(&actions),
    ]);
    let lines: Vec<&str> = run.stdout.lines().collect();
    assert_eq!(lines.len(), 20, "one line per action:\n{}", run.stdout);
    let (want_obs, want_rewards) = (rows(&case["obs"]), floats(&case["rewards"]));
    for (t, line) in lines.iter().enumerate() {
        let record: Value =
            serde_json::from_str(line).unwrap_or_else(|e| panic!("line {t} {line:?}: {e}"));
        let keys: Vec<&String> = record.as_object().expect("an object").keys().collect();
        assert_eq!(
            keys,
            ["obs", "reward", "terminated", "truncated"],
            "line {t}"
        );
        assert_close(
            &format!("step {t} obs"),
            &floats(&record["obs"]),
            &want_obs[t],
            1e-6,
        );
        assert_close(
            &format!("step {t} reward"),
            &[record["reward"].as_f64().unwrap()],
            &[want_rewards[t]],
            1e-6,
        );
        assert_eq!(record["terminated"], case["terminated"][t], "step {t}");
        assert_eq!(record["truncated"], false, "step {t}");
    }
}

#[test]
fn replay_errors_name_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let (init, actions, _) = hopper_case(dir.path(), 5);
    let replay = |env: &str, init: &Path, actions: &Path| {
        fails(&[
            "replay",
            "--env",
            env,
            "--init",
            path_str(init),
            "--actions",
            path_str(actions),
        ])
    };

    let missing = dir.path().join("no_such_init.json");
    let run = replay("hopper", &missing, &actions);
    assert!(
        run.stderr.contains(path_str(&missing)) && run.stderr.contains("cannot read"),
        "{}",
        run.stderr
    );
    assert!(run.stdout.is_empty());

    let missing = dir.path().join("no_such_actions.jsonl");
    let run = replay("hopper", &init, &missing);
    assert!(run.stderr.contains(path_str(&missing)), "{}", run.stderr);

    let malformed = dir.path().join("malformed.json");
    std::fs::write(&malformed, r#"{"qpos": [0, 1.25, 0"#).unwrap();
    let run = replay("hopper", &malformed, &actions);
    assert!(
        run.stderr.contains("malformed.json")
            && run.stderr.contains(r#"{"qpos": [...], "qvel": [...]}"#),
        "{}",
        run.stderr
    );

    let unknown_key = dir.path().join("unknown_key.json");
    std::fs::write(
        &unknown_key,
        r#"{"qpos": [0, 1.25, 0, 0, 0, 0], "qvel": [0, 0, 0, 0, 0, 0], "time": 3}"#,
    )
    .unwrap();
    let run = replay("hopper", &unknown_key, &actions);
    assert!(
        run.stderr.contains("unknown_key.json") && run.stderr.contains("time"),
        "{}",
        run.stderr
    );

    let short_state = dir.path().join("short_state.json");
    std::fs::write(
        &short_state,
        r#"{"qpos": [0, 1.25, 0, 0, 0], "qvel": [0, 0, 0, 0, 0, 0]}"#,
    )
    .unwrap();
    let run = replay("hopper", &short_state, &actions);
    assert!(
        run.stderr.contains("short_state.json")
            && run.stderr.contains("qpos")
            && run.stderr.contains("length 5")
            && run.stderr.contains("needs 6"),
        "{}",
        run.stderr
    );

    // Line 3 has two entries: the first two steps are printed, then the error names the file and the line.
    let bad_length = dir.path().join("bad_length.jsonl");
    std::fs::write(
        &bad_length,
        "[0.1, 0.2, 0.3]\n[0, 0, 0]\n[0.5, 0.5]\n[0, 0, 0]\n",
    )
    .unwrap();
    let run = replay("hopper", &init, &bad_length);
    assert_eq!(run.stdout.lines().count(), 2, "{}", run.stdout);
    assert!(
        run.stderr.contains("bad_length.jsonl line 3")
            && run.stderr.contains("2 entries")
            && run.stderr.contains("hopper takes 3"),
        "{}",
        run.stderr
    );

    let not_json = dir.path().join("not_json.jsonl");
    std::fs::write(&not_json, "[0, 0, 0]\n[0, zero, 0]\n").unwrap();
    let run = replay("hopper", &init, &not_json);
    assert!(
        run.stderr.contains("not_json.jsonl line 2") && run.stderr.contains("JSON array"),
        "{}",
        run.stderr
    );

    let run = replay("hopperr", &init, &actions);
    assert!(run.stderr.contains("\"hopperr\""), "{}", run.stderr);
}

fn episode_lines(stdout: &str) -> Vec<&str> {
    stdout
        .lines()
        .filter(|l| l.starts_with("episode"))
        .collect()
}

#[test]
fn rollout_prints_episodes_and_a_summary_reproducibly() {
    let args = [
        "rollout",
        "--env",
        "hopper",
        "--policy",
        "random",
        "--episodes",
        "3",
        "--seed",
        "1",
    ];
    let first = ok(&args);
    let lines: Vec<&str> = first.stdout.lines().collect();
    assert_eq!(
        lines.len(),
        4,
        "three episodes and a summary:\n{}",
        first.stdout
    );
    let episodes = episode_lines(&first.stdout);
    assert_eq!(episodes.len(), 3, "{}", first.stdout);
    let mut total_steps = 0;
    for (k, line) in episodes.iter().enumerate() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        // episode K return R length L terminated|truncated
        assert_eq!(
            (fields[0], fields[1], fields[2], fields[4]),
            ("episode", k.to_string().as_str(), "return", "length"),
            "{line}"
        );
        fields[3].parse::<f64>().expect("a return");
        let length: usize = fields[5].parse().expect("a length");
        assert!((1..=1000).contains(&length), "{line}");
        assert!(["terminated", "truncated"].contains(&fields[6]), "{line}");
        total_steps += length;
    }
    let summary = lines[3];
    assert!(
        summary.starts_with("hopper: 3 episodes")
            && summary.contains("steps/s")
            && summary.contains(&format!("{total_steps} steps")),
        "summary: {summary}"
    );

    let second = ok(&args);
    assert_eq!(
        episode_lines(&second.stdout),
        episodes,
        "the same seed gives the same episodes"
    );
    let mut other_seed = args;
    other_seed[8] = "2";
    assert_ne!(
        episode_lines(&ok(&other_seed).stdout),
        episodes,
        "the seed matters"
    );

    // Several environments: the episodes do not depend on the thread count.
    let parallel = |threads: &str| {
        let run = ok(&[
            "rollout",
            "--env",
            "hopper",
            "--episodes",
            "6",
            "--seed",
            "3",
            "--num-envs",
            "4",
            "--threads",
            threads,
        ]);
        episode_lines(&run.stdout)
            .into_iter()
            .map(str::to_string)
            .collect::<Vec<_>>()
    };
    assert_eq!(parallel("1"), parallel("2"));
}

#[test]
fn rollout_errors_are_clear() {
    let run = fails(&["rollout", "--env", "hoppr", "--episodes", "1"]);
    assert!(
        run.stderr.contains("\"hoppr\"") && run.stderr.contains("hopper"),
        "names the env and the known ones: {}",
        run.stderr
    );
    assert!(run.stdout.is_empty());

    let run = fails(&["rollout", "--env", "hopper", "--episodes", "0"]);
    assert!(run.stderr.contains("--episodes"), "{}", run.stderr);

    let run = fails(&[
        "rollout",
        "--env",
        "hopper",
        "--env-config",
        "{max_episode_steps: 5",
    ]);
    assert!(run.stderr.contains("--env-config"), "{}", run.stderr);

    let run = fails(&[
        "rollout",
        "--env",
        "hopper",
        "--env-config",
        r#"{"max_episode_step": 5}"#,
    ]);
    assert!(
        run.stderr.contains("max_episode_step") && run.stderr.contains("hopper"),
        "{}",
        run.stderr
    );
}

#[test]
fn rollout_into_a_closed_pipe_exits_cleanly() {
    // A random hopper falls within ~20 steps: 5000 episode lines (~55 bytes each) overflow a 64 KiB pipe.
    let args = [
        "rollout",
        "--env",
        "hopper",
        "--episodes",
        "5000",
        "--threads",
        "1",
    ];
    let run = read_one_line_then_close(&args);
    assert!(
        run.stdout.starts_with("episode    0  return"),
        "{}",
        run.stdout
    );
    assert_closed_stdout_is_success(&args, &run);
}

#[test]
fn gen_centipede_prints_the_committed_models() {
    let run = ok(&["gen", "centipede", "--legs", "6"]);
    let committed = std::fs::read_to_string(repo_path("models/centipede_six.xml")).unwrap();
    assert!(
        run.stdout == committed,
        "gen centipede --legs 6 differs from models/centipede_six.xml"
    );

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("four.xml");
    let run = ok(&["gen", "centipede", "--legs", "4", "--out", path_str(&out)]);
    assert!(run.stdout.is_empty(), "--out writes nothing to stdout");
    let committed = std::fs::read_to_string(repo_path("models/centipede_four.xml")).unwrap();
    assert!(
        std::fs::read_to_string(&out).unwrap() == committed,
        "--out file differs from models/centipede_four.xml"
    );
}

#[test]
fn gen_centipede_rejects_bad_leg_counts() {
    for legs in ["5", "0"] {
        let run = fails(&["gen", "centipede", "--legs", legs]);
        assert!(
            run.stderr.contains("even") && run.stderr.contains(&format!("got {legs}")),
            "--legs {legs}: {}",
            run.stderr
        );
        assert!(run.stdout.is_empty());
    }
    let run = fails(&["gen", "centipede", "--legs", "-2"]);
    assert!(run.stderr.contains("--legs"), "{}", run.stderr);

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("missing_dir").join("x.xml");
    let run = fails(&["gen", "centipede", "--legs", "4", "--out", path_str(&out)]);
    assert!(run.stderr.contains(path_str(&out)), "{}", run.stderr);
}

#[test]
fn gen_centipede_write_errors_say_write() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("missing_dir").join("x.xml");
    let run = fails(&["gen", "centipede", "--legs", "4", "--out", path_str(&out)]);
    assert!(
        run.stderr.contains("write") && !run.stderr.contains("read"),
        "{}",
        run.stderr
    );
}

#[test]
fn error_messages_do_not_repeat_their_cause() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing_model.xml");
    let config = json!({ "model": missing }).to_string();
    let run = fails(&[
        "rollout",
        "--env",
        "hopper",
        "--episodes",
        "1",
        "--env-config",
        &config,
    ]);
    assert!(run.stderr.contains("missing_model.xml"), "{}", run.stderr);
    assert_eq!(
        run.stderr.matches("No such file or directory").count(),
        1,
        "{}",
        run.stderr
    );
}

/// `bench flops` accounts every part of a tiny CoordiGraph step (the invariant layer's product reads the folded
/// Gram inputs: 45 + H + 9 columns at k = 16, not k(k+1)/2 + H + 9 = 161) and refuses a config of another policy,
/// naming its kind.
#[test]
fn bench_flops_accounts_every_part_and_refuses_other_policies() {
    let run = |config: &str, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_coordigraph"))
            .args([
                "bench",
                "flops",
                "--config",
                config,
                "--warmup",
                "1",
                "--iterations",
                "2",
            ])
            .args(extra)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("run coordigraph")
    };
    let tiny = [
        "--set",
        "policy.hidden=16",
        "--set",
        "policy.node_hidden=8",
        "--set",
        "policy.network=[16]",
        "--set",
        "policy.matrix_embedding=16",
        "--set",
        "policy.propagation_steps=2",
    ];
    let out = run("configs/coordigraph/hopper.json", &tiny);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for part in [
        "input networks",
        "channel mix Z W_z",
        "Gram vech(R) and norms",
        "invariant layer",
        "messages",
        "scalar update (GRU)",
        "mixing-matrix head W_c h",
        "vector update Z'C",
        "torque heads",
        "value head",
    ] {
        assert!(
            stdout.lines().any(|l| l.starts_with(part)),
            "no row for {part}:\n{stdout}"
        );
    }
    let invariant = stdout
        .lines()
        .find(|l| l.starts_with("invariant layer"))
        .unwrap();
    assert!(invariant.contains("128×70×8"), "{invariant}");
    assert!(
        stdout
            .lines()
            .last()
            .is_some_and(|l| l.contains("of the sgemm ceiling")),
        "{stdout}"
    );
    let out = run("configs/nervenet/hopper.json", &[]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(
            "bench flops accounts a CoordiGraph policy; the config's policy.kind is `nervenet`"
        ),
        "{stderr}"
    );
}
