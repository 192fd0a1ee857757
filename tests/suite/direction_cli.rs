//! `coordigraph eval --headings` and `coordigraph act` on tiny trained runs (2048 steps): per-heading returns for
//! every policy, saved (`--save`), archived and tabulated from the records (`table --headings`), CoordiGraph's
//! unchanged output on a turned state with a turned heading, the MLP's d input, and clear errors for bad input.

use crate::common;

use std::path::{Path, PathBuf};

use common::{cli_fails, cli_ok, train_config};
use coordigraph::envs::direction::turn_free_root;
use coordigraph::envs::make_env;
use serde_json::{json, Value};

/// `--set` arguments of a tiny run of a few thousand steps.
const SHORT: [&str; 18] = [
    "--set",
    "ppo.total_steps=2048",
    "--set",
    "ppo.num_envs=2",
    "--set",
    "ppo.num_steps=512",
    "--set",
    "ppo.num_minibatches=4",
    "--set",
    "ppo.update_epochs=1",
    "--set",
    "run.eval_every=0",
    "--set",
    "run.final_eval_episodes=1",
    "--set",
    "env.settings.max_episode_steps=60",
    "--set",
    "run.threads=1",
];

fn train(kind: &str, env: &str, out: &Path, extra: &[&str]) {
    train_config(&format!("configs/{kind}/{env}.json"), out, &SHORT, extra);
}

/// (heading, mean, std) per line of `eval --headings`.
fn heading_returns(stdout: &str) -> Vec<(f64, f64, f64)> {
    stdout
        .lines()
        .filter_map(|line| line.strip_prefix("heading "))
        .map(|rest| {
            let words: Vec<&str> = rest.split_whitespace().collect();
            let number = |w: &str| w.trim_end_matches('°').parse::<f64>().unwrap();
            // "<deg>°  return <mean> ± <std> over <n> ..."
            assert_eq!((words[1], words[3]), ("return", "±"), "{rest}");
            (number(words[0]), number(words[2]), number(words[4]))
        })
        .collect()
}

fn eval_headings(run: &Path, headings: &str, extra: &[&str]) -> Vec<(f64, f64, f64)> {
    let mut args = vec![
        "eval",
        "--run",
        run.to_str().unwrap(),
        "--episodes",
        "2",
        "--deterministic",
        "--headings",
        headings,
    ];
    args.extend(extra);
    heading_returns(&cli_ok(&args).stdout)
}

/// A CentipedeFour state after a few steps, lifted off the floor (so that turning it is exact, see
/// tests/suite/direction_symmetry.rs), written as `act` and `replay` read it.
fn state_file(dir: &Path, name: &str, turn: f64) -> PathBuf {
    let mut env = make_env("centipede_four", &Value::Null).unwrap();
    let mut obs = env.reset_with_seed(2).unwrap();
    for t in 0..8 {
        let action: Vec<f64> = (0..10).map(|a| (0.4 * (t + a) as f64).sin()).collect();
        env.step(&action, &mut obs).unwrap();
    }
    let (mut qpos, mut qvel) = (env.data().qpos().to_vec(), env.data().qvel().to_vec());
    qpos[2] += 2.0;
    turn_free_root(&mut qpos, &mut qvel, 0, 0, turn);
    let path = dir.join(name);
    std::fs::write(&path, json!({ "qpos": qpos, "qvel": qvel }).to_string()).unwrap();
    path
}

/// The JSON line `act` prints: (mean, log_std, value).
fn act(run: &Path, init: &Path, extra: &[&str]) -> (Vec<f64>, Vec<f64>, f64) {
    let mut args = vec![
        "act",
        "--run",
        run.to_str().unwrap(),
        "--init",
        init.to_str().unwrap(),
    ];
    args.extend(extra);
    let out = cli_ok(&args);
    let lines: Vec<&str> = out.stdout.lines().collect();
    assert_eq!(lines.len(), 1, "one JSON line: {}", out.stdout);
    let v: Value = serde_json::from_str(lines[0]).unwrap();
    let floats = |v: &Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    (
        floats(&v["mean"]),
        floats(&v["log_std"]),
        v["value"].as_f64().unwrap(),
    )
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn eval_headings_and_act_work_for_every_policy() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = [
        ("coordigraph", vec![]),
        ("nervenet", vec!["--set", "env.settings.direction=random"]),
        (
            "mlp",
            vec![
                "--set",
                "env.settings.direction=random",
                "--set",
                "env.settings.initial_yaw=match",
            ],
        ),
    ];
    let state = state_file(tmp.path(), "state.json", 0.0);
    let angle = 1.1f64;
    let turned = state_file(tmp.path(), "turned.json", angle);
    let turned_heading = format!("env.settings.heading_deg={}", angle.to_degrees());
    let mut headings_by_kind = Vec::new();
    for (kind, extra) in runs {
        let run = tmp.path().join(kind);
        train(kind, "centipede_four", &run, &extra);

        let per_heading = eval_headings(&run, "0,90,180,270", &["--save"]);
        assert_eq!(
            per_heading.iter().map(|r| r.0).collect::<Vec<_>>(),
            [0.0, 90.0, 180.0, 270.0],
            "{kind}"
        );
        assert!(
            per_heading
                .iter()
                .all(|&(_, mean, std)| mean.is_finite() && std >= 0.0),
            "{kind}: {per_heading:?}"
        );

        let (mean, log_std, value) = act(&run, &state, &[]);
        assert_eq!((mean.len(), log_std.len()), (10, 10), "{kind}");
        assert!(value.is_finite() && mean.iter().all(|m| m.is_finite()));
        // An explicit checkpoint file of the run gives the same output as the newest.
        let checkpoint = std::fs::read_dir(run.join("checkpoints"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.extension().is_some_and(|e| e == "ckpt"))
            .expect("a checkpoint file");
        let explicit = act(
            &run,
            &state,
            &["--checkpoint", checkpoint.to_str().unwrap()],
        );
        assert_eq!(explicit, (mean.clone(), log_std.clone(), value), "{kind}");

        let (turned_mean, _, turned_value) = act(&run, &turned, &["--set", &turned_heading]);
        let (dm, dv) = (max_diff(&mean, &turned_mean), (value - turned_value).abs());
        if kind == "coordigraph" {
            // f32 parameters and inputs: equal to single precision.
            assert!(
                dm < 1e-4 && dv < 1e-4,
                "CoordiGraph on the turned state: actions moved {dm:.2e}, value {dv:.2e}"
            );
        } else {
            assert!(
                dm > 1e-4,
                "{kind} on the turned state: actions moved only {dm:.2e}"
            );
        }
        if kind == "mlp" {
            // Trained with random directions, the MLP reads d: the heading alone changes its output.
            let (mean90, _, _) = act(&run, &state, &["--set", "env.settings.heading_deg=90"]);
            assert!(max_diff(&mean, &mean90) > 1e-5, "the MLP ignores d");
        }
        headings_by_kind.push((kind, per_heading));
    }

    // --save kept each evaluation in headings.json, the record keeps it, and `table --headings` prints it from
    // the records (one seed per row: std 0), the runs trained with random directions labelled by --variant.
    let records = tmp.path().join("records");
    let mut archive = vec!["archive"];
    let run_args: Vec<String> = ["coordigraph", "nervenet", "mlp"]
        .iter()
        .map(|kind| tmp.path().join(kind).display().to_string())
        .collect();
    archive.extend(run_args.iter().map(String::as_str));
    archive.extend(["--into", records.to_str().unwrap()]);
    cli_ok(&archive);
    let table = cli_ok(&[
        "table",
        records.to_str().unwrap(),
        "--headings",
        "--variant",
        "env.settings.direction",
    ])
    .stdout;
    assert!(
        table.contains("| agent | model | seeds | 0° | 90° | 180° | 270° | worst / best |"),
        "{table}"
    );
    assert!(
        table.contains("\n\nEach cell: the mean ± std over the row's seeds of each run's mean return over 2 deterministic episodes"),
        "{table}"
    );
    for (kind, per_heading) in &headings_by_kind {
        let name = match *kind {
            "coordigraph" => "CoordiGraph",
            "nervenet" => "Traditional graph (direction=random)",
            _ => "MLP (direction=random)",
        };
        let cells: String = per_heading
            .iter()
            .map(|(_, mean, _)| format!(" {mean:.1} ± 0.0 |"))
            .collect();
        let row = format!("| centipede_four | {name} | s0 |{cells}");
        assert!(table.contains(&row), "{row} missing from:\n{table}");
    }

    // At heading 0 a run trained on the default task evaluates exactly as plain `eval` does.
    let run = tmp.path().join("coordigraph");
    let plain = cli_ok(&[
        "eval",
        "--run",
        run.to_str().unwrap(),
        "--episodes",
        "2",
        "--deterministic",
    ]);
    let zero = eval_headings(&run, "0", &[]);
    let summary = plain.stdout.lines().last().unwrap();
    assert!(
        summary.contains(&format!("return {:.3} ± {:.3}", zero[0].1, zero[0].2)),
        "{summary} vs {zero:?}"
    );
}

#[test]
fn act_and_eval_headings_reject_bad_input_clearly() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("mlp");
    train(
        "mlp",
        "centipede_four",
        &run,
        &["--set", "ppo.total_steps=1024"],
    );
    let good = state_file(tmp.path(), "state.json", 0.0);
    let state: Value = serde_json::from_str(&std::fs::read_to_string(&good).unwrap()).unwrap();
    let run_arg = run.to_str().unwrap();
    let write = |name: &str, text: String| {
        let path = tmp.path().join(name);
        std::fs::write(&path, text).unwrap();
        path
    };

    let mut short = state.clone();
    short["qpos"].as_array_mut().unwrap().pop();
    let short = write("short.json", short.to_string());
    let mut long = state.clone();
    long["qvel"].as_array_mut().unwrap().push(json!(0.0));
    let long = write("long.json", long.to_string());
    let huge = write(
        "huge.json",
        state
            .to_string()
            .replacen("\"qvel\":[", "\"qvel\":[1e999,", 1),
    );
    let text = write("text.json", r#"{"qpos": "up", "qvel": []}"#.into());
    let extra = write(
        "extra.json",
        json!({ "qpos": state["qpos"], "qvel": state["qvel"], "ctrl": [] }).to_string(),
    );
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (vec!["--init", short.to_str().unwrap()], vec!["qpos", "17"]),
        (vec!["--init", long.to_str().unwrap()], vec!["qvel", "16"]),
        (
            vec!["--init", huge.to_str().unwrap()],
            vec!["huge.json", "number"],
        ),
        (
            vec!["--init", text.to_str().unwrap()],
            vec!["text.json", "qpos"],
        ),
        (vec!["--init", extra.to_str().unwrap()], vec!["ctrl"]),
        (
            vec!["--init", "missing.json"],
            vec!["cannot read", "missing.json"],
        ),
        (
            vec![
                "--init",
                good.to_str().unwrap(),
                "--set",
                "env.settings.no_such_key=1",
            ],
            vec!["no_such_key"],
        ),
        (
            vec![
                "--init",
                good.to_str().unwrap(),
                "--set",
                "env.settings.direction=sideways",
            ],
            vec!["direction", "sideways"],
        ),
        (
            vec!["--init", good.to_str().unwrap(), "--set", "ppo.lr=0.1"],
            vec!["ppo.lr", "env.settings"],
        ),
        (
            // The MLP was trained without d: showing it changes the observation the policy reads.
            vec![
                "--init",
                good.to_str().unwrap(),
                "--set",
                "env.settings.observe_direction=true",
            ],
            vec!["inputs"],
        ),
        (
            vec![
                "--init",
                good.to_str().unwrap(),
                "--checkpoint",
                good.to_str().unwrap(),
            ],
            vec!["checkpoint", "state.json"],
        ),
    ];
    for (args, needles) in cases {
        let mut all = vec!["act", "--run", run_arg];
        all.extend(&args);
        let out = cli_fails(&all);
        for needle in needles {
            assert!(
                out.stderr.contains(needle),
                "act {args:?}: {needle:?} not in\n{}",
                out.stderr
            );
        }
    }

    // Planar agents have no heading to turn.
    let hopper = tmp.path().join("hopper");
    train("mlp", "hopper", &hopper, &["--set", "ppo.total_steps=1024"]);
    let out = cli_fails(&[
        "eval",
        "--run",
        hopper.to_str().unwrap(),
        "--headings",
        "0,90",
    ]);
    assert!(
        out.stderr.contains("planar") && out.stderr.contains("hopper"),
        "{}",
        out.stderr
    );
    assert_eq!(
        out.stderr.matches("at heading").count(),
        1,
        "the heading is named once: {}",
        out.stderr
    );
    let out = cli_fails(&["eval", "--run", run_arg, "--headings", "0,north"]);
    assert!(out.stderr.contains("north"), "{}", out.stderr);
    // The same direction twice (0 and 360, 90 and -270) is refused before anything is evaluated, as is a heading
    // that is not a finite number.
    for (list, needle) in [
        ("0,90,360", "0° and 360°"),
        ("90,-270", "90° and -270°"),
        ("0,inf", "inf is not a finite number"),
    ] {
        let out = cli_fails(&["eval", "--run", run_arg, "--headings", list]);
        assert!(out.stderr.contains(needle), "{list}: {}", out.stderr);
    }

    // --save belongs to --headings; `table --headings` needs every run's headings.json and names the one without.
    let out = cli_fails(&["eval", "--run", run_arg, "--save"]);
    assert!(out.stderr.contains("--headings"), "{}", out.stderr);
    let out = cli_fails(&["table", run_arg, "--headings"]);
    assert!(
        out.stderr.contains("has no headings.json") && out.stderr.contains(run_arg),
        "{}",
        out.stderr
    );
    let out = cli_fails(&["table", run_arg, "--headings", "--paper"]);
    assert!(out.stderr.contains("--paper"), "{}", out.stderr);
    // Runs evaluated differently are not put in one table.
    cli_ok(&["eval", "--run", run_arg, "--headings", "0,90", "--save"]);
    let other = tmp.path().join("other");
    train(
        "mlp",
        "centipede_four",
        &other,
        &["--set", "ppo.total_steps=1024", "--set", "run.seed=1"],
    );
    cli_ok(&[
        "eval",
        "--run",
        other.to_str().unwrap(),
        "--headings",
        "0,180",
        "--save",
    ]);
    let out = cli_fails(&["table", run_arg, other.to_str().unwrap(), "--headings"]);
    assert!(
        out.stderr.contains("evaluated differently") && out.stderr.contains("180"),
        "{}",
        out.stderr
    );
}
