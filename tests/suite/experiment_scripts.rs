//! The experiment scripts end to end at tiny scale: `graph_evidence.sh` trains every model and seed into its run
//! directories and prints their table, skips finished runs when rerun, and `generalisation.sh` builds its
//! transfer table from those runs (zero-shot, fine-tuned and from-scratch columns; the MLP only from scratch),
//! keeps its zero-shot evaluations, and `--table` reprints that table from the runs' records alone;
//! `lib.sh`'s `train_run`, which all of them use, trains, skips, resumes and reports a failed run by its log;
//! the ablation studies' sweep files resolve to Table 2's run configs with only their flag changed;
//! `table2.sh` trains every model and seed at the benchmark size, archives them and prints the statistics;
//! `direction.sh` trains with random directions, evaluates those runs and Table 2's at four headings, completes
//! their records and prints `table --headings`; `scripts/bench/speedup.sh` refuses bad input, naming it.

use crate::common;

use std::path::Path;
use std::process::Command;

use common::{repo_path, TINY_TRAINING};
use coordigraph::run::overrides::apply_overrides;
use coordigraph::run::HeadingsRecord;
use coordigraph::sweep::{SweepFile, SweepPlan};
use serde_json::Value;

/// Runs a script from `scripts/experiments` with the test's binary and `vars`.
fn run_script(name: &str, args: &[&Path], vars: &[(&str, &str)]) -> std::process::Output {
    Command::new("bash")
        .arg(repo_path(&format!("scripts/experiments/{name}")))
        .args(args)
        .env("COORDIGRAPH_BIN", env!("CARGO_BIN_EXE_coordigraph"))
        .envs(vars.iter().copied())
        .output()
        .expect("run bash")
}

/// Runs a script as `run_script` does and returns its stdout, failing the test if the script fails.
fn script(name: &str, args: &[&Path], vars: &[(&str, &str)]) -> String {
    let output = run_script(name, args, vars);
    let stdout = String::from_utf8(output.stdout).unwrap();
    assert!(
        output.status.success(),
        "{name} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    stdout
}

fn final_return(run: &Path) -> f64 {
    let text = std::fs::read_to_string(run.join("summary.json"))
        .unwrap_or_else(|e| panic!("{}: {e}", run.display()));
    let summary: Value = serde_json::from_str(&text).unwrap();
    summary["final_return_mean"].as_f64().unwrap()
}

/// Checks the runs `<env>-<model>-s<seed>` that a campaign script trained into `out` with `SET` giving
/// `ppo.num_steps` 16 and `ARCHIVE` = `records`: each run has its seed and the override, its final return is in
/// the printed `table`, and its record is archived without checkpoints; `check` sees each run's resolved config.
fn check_trained_runs(
    out: &Path,
    records: &Path,
    table: &str,
    env: &str,
    seeds: std::ops::Range<u64>,
    check: impl Fn(&str, &Value),
) {
    for model in ["mlp", "nervenet", "coordigraph"] {
        for seed in seeds.clone() {
            let run = out.join(format!("{env}-{model}-s{seed}"));
            let config = std::fs::read_to_string(run.join("config.json")).unwrap();
            let config: Value = serde_json::from_str(&config).unwrap();
            assert_eq!(config["run"]["seed"], seed, "{}", run.display());
            assert_eq!(config["ppo"]["num_steps"], 16, "SET did not reach the run");
            check(model, &config);
            let shown = format!("{:.1} (s{seed})", final_return(&run));
            assert!(table.contains(&shown), "{shown} missing from:\n{table}");
            let record = records.join(format!("{env}-{model}-s{seed}"));
            assert_eq!(final_return(&record), final_return(&run));
            assert!(!record.join("checkpoints").exists());
        }
    }
}

/// The Markdown row of `table` whose first cells are `model` and `seed`, split into cells.
fn row<'a>(table: &'a str, model: &str, seed: &str) -> Vec<&'a str> {
    table
        .lines()
        .map(|line| {
            line.trim_matches('|')
                .split('|')
                .map(str::trim)
                .collect::<Vec<_>>()
        })
        .find(|cells| cells.len() > 2 && cells[0] == model && cells[1] == seed)
        .unwrap_or_else(|| panic!("no row for {model} seed {seed} in:\n{table}"))
}

#[test]
fn evidence_then_generalisation_at_tiny_scale() {
    let tmp = tempfile::tempdir().unwrap();
    let evidence = tmp.path().join("evidence");
    // TINY_TRAINING's overrides, except the step budget, which the script sets from STEPS.
    let set = TINY_TRAINING[2..].join(" ");
    let records = tmp.path().join("records");
    let vars = [
        ("ENVS", "centipede_four"),
        ("STEPS", "32"),
        ("SET", set.as_str()),
        ("ARCHIVE", records.to_str().unwrap()),
    ];
    let table = script("graph_evidence.sh", &[&evidence], &vars);
    check_trained_runs(
        &evidence,
        &records,
        &table,
        "centipede_four",
        0..3,
        |_, _| {},
    );
    // A rerun trains nothing: every run has its summary, so no log grows.
    let log = evidence.join("centipede_four-nervenet-s1.log");
    let before = std::fs::read_to_string(&log).unwrap();
    script("graph_evidence.sh", &[&evidence], &vars);
    assert_eq!(std::fs::read_to_string(&log).unwrap(), before);

    let out = tmp.path().join("generalisation");
    let out_records = tmp.path().join("generalisation-records");
    let vars = [
        ("FT_STEPS", "32"),
        ("ARCHIVE", out_records.to_str().unwrap()),
    ];
    let table = script("generalisation.sh", &[&evidence, &out], &vars);
    for model in ["coordigraph", "nervenet"] {
        let cells = row(&table, model, "2");
        assert_eq!(cells.len(), 9, "{cells:?}");
        let source = evidence.join(format!("centipede_four-{model}-s2"));
        assert_eq!(cells[2], format!("{:.1}", final_return(&source)));
        for (column, env, mode) in [
            (5, "centipede_six", "tuned"),
            (6, "centipede_ten", "tuned"),
            (7, "centipede_six", "scratch"),
            (8, "centipede_ten", "scratch"),
        ] {
            let run = out.join(format!("centipede_four-{model}-s2-to-{env}-{mode}"));
            assert_eq!(
                cells[column],
                format!("{:.1}", final_return(&run)),
                "{model} {env} {mode}"
            );
        }
        for zero_shot in &cells[3..5] {
            zero_shot
                .parse::<f64>()
                .unwrap_or_else(|_| panic!("zero-shot cell {zero_shot:?}"));
        }
    }
    // The mean rows are the seeds' mean ± population std of the unrounded values, as `coordigraph table` has them.
    let scratch_six: Vec<f64> = (0..3)
        .map(|seed| {
            final_return(&out.join(format!(
                "centipede_four-coordigraph-s{seed}-to-centipede_six-scratch"
            )))
        })
        .collect();
    let mean = scratch_six.iter().sum::<f64>() / 3.0;
    let std = (scratch_six.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / 3.0).sqrt();
    let means = row(&table, "coordigraph", "mean ± std");
    assert_eq!(means[7], format!("{mean:.1} ± {std:.1}"), "{table}");
    assert_eq!(row(&table, "mlp", "mean ± std")[3], "—");
    let mlp = row(&table, "mlp", "0");
    assert_eq!(&mlp[3..7], ["—"; 4]);
    let scratch = out.join("centipede_four-mlp-s0-to-centipede_ten-scratch");
    assert_eq!(mlp[8], format!("{:.1}", final_return(&scratch)));
    assert!(!out
        .join("centipede_four-mlp-s0-to-centipede_ten-tuned")
        .exists());

    // The zero-shot evaluations are kept (one per graph source and agent), so a rerun repeats none of them.
    let zero_shots = std::fs::read_to_string(out.join("zero_shot.tsv")).unwrap();
    assert_eq!(zero_shots.lines().count(), 2 * 3 * 2, "{zero_shots}");
    assert_eq!(
        script("generalisation.sh", &[&evidence, &out], &vars),
        table
    );
    assert_eq!(
        std::fs::read_to_string(out.join("zero_shot.tsv")).unwrap(),
        zero_shots
    );
    // --table reprints the same table from the records alone (no checkpoints), and trains nothing.
    assert_eq!(
        std::fs::read_to_string(out_records.join("zero_shot.tsv")).unwrap(),
        zero_shots
    );
    let table_only = Path::new("--table");
    assert_eq!(
        script(
            "generalisation.sh",
            &[table_only, &records, &out_records],
            &[]
        ),
        table
    );
    // A missing record fails the reprint, naming it, rather than training it.
    let missing = out_records.join("centipede_four-nervenet-s1-to-centipede_ten-scratch");
    std::fs::remove_dir_all(&missing).unwrap();
    let failed = run_script(
        "generalisation.sh",
        &[table_only, &records, &out_records],
        &[],
    );
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(!failed.status.success(), "{stderr}");
    assert!(stderr.contains(&missing.display().to_string()), "{stderr}");
    assert!(!missing.exists());

    // MLP sources only: no zero-shot column, so nothing is evaluated and no zero-shot file is archived.
    let mlp_only = tmp.path().join("mlp-evidence");
    std::fs::create_dir(&mlp_only).unwrap();
    for seed in 0..3 {
        let name = format!("centipede_four-mlp-s{seed}");
        std::fs::rename(evidence.join(&name), mlp_only.join(&name)).unwrap();
    }
    let mlp_records = tmp.path().join("mlp-records");
    let mlp_vars = [
        ("FT_STEPS", "32"),
        ("ARCHIVE", mlp_records.to_str().unwrap()),
    ];
    let mlp_out = tmp.path().join("mlp-generalisation");
    let mlp_table = script("generalisation.sh", &[&mlp_only, &mlp_out], &mlp_vars);
    assert_eq!(row(&mlp_table, "mlp", "1")[3], "—");
    assert!(!mlp_out.join("zero_shot.tsv").exists());
    assert!(!mlp_records.join("zero_shot.tsv").exists());
    assert!(mlp_records
        .join("centipede_four-mlp-s1-to-centipede_six-scratch")
        .join("summary.json")
        .exists());
}

/// Sources `scripts/experiments/lib.sh` and calls `train_run dir args...` with the test's binary.
fn train_run(dir: &Path, args: &[&str]) -> std::process::Output {
    train_run_with(dir, args, &[])
}

fn train_run_with(dir: &Path, args: &[&str], vars: &[(&str, &Path)]) -> std::process::Output {
    let lib = repo_path("scripts/experiments/lib.sh");
    Command::new("bash")
        .arg("-c")
        .arg(format!("source '{}' && train_run \"$@\"", lib.display()))
        .arg("train_run")
        .arg(dir)
        .args(args)
        .env("bin", env!("CARGO_BIN_EXE_coordigraph"))
        .envs(vars.iter().copied())
        .output()
        .expect("run bash")
}

#[test]
fn train_run_trains_skips_resumes_and_names_the_log_of_a_failed_run() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let log = tmp.path().join("run.log");
    let config = repo_path("configs/mlp/hopper.json");
    let mut args = vec!["--config", config.to_str().unwrap()];
    args.extend(TINY_TRAINING);
    let fresh = train_run(&dir, &args);
    assert!(fresh.status.success(), "{fresh:?}");
    assert!(String::from_utf8_lossy(&fresh.stdout).contains("final return"));
    let trained = final_return(&dir);

    // Finished: nothing runs, nothing printed.
    let log_before = std::fs::read_to_string(&log).unwrap();
    let skipped = train_run(&dir, &args);
    assert!(
        skipped.status.success() && skipped.stdout.is_empty(),
        "{skipped:?}"
    );
    assert_eq!(std::fs::read_to_string(&log).unwrap(), log_before);

    // Interrupted (a checkpoint, no summary): continues from the checkpoint, to the same result.
    std::fs::remove_file(dir.join("summary.json")).unwrap();
    let resumed = train_run(&dir, &args);
    assert!(resumed.status.success(), "{resumed:?}");
    assert!(std::fs::read_to_string(&log).unwrap()[log_before.len()..].contains("resuming"));
    assert_eq!(final_return(&dir), trained);

    // Archived, then its directory gone (a later session): the record stands for it, nothing is trained.
    let records = tmp.path().join("records");
    let archived = train_run_with(&dir, &args, &[("ARCHIVE", &records)]);
    assert!(archived.status.success(), "{archived:?}");
    let moved = tmp.path().join("kept");
    std::fs::rename(&dir, &moved).unwrap();
    let log_before = std::fs::read_to_string(&log).unwrap();
    let skipped = train_run_with(&dir, &args, &[("ARCHIVE", &records)]);
    assert!(
        skipped.status.success() && skipped.stdout.is_empty(),
        "{skipped:?}"
    );
    assert!(!dir.exists());
    assert_eq!(std::fs::read_to_string(&log).unwrap(), log_before);
    std::fs::rename(&moved, &dir).unwrap();

    // A run that cannot continue fails the call, and the message names its log.
    std::fs::remove_file(dir.join("summary.json")).unwrap();
    std::fs::write(dir.join("config.json"), "{").unwrap();
    let failed = train_run(&dir, &args);
    assert!(!failed.status.success());
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(
        stderr.contains("failed") && stderr.contains(&log.display().to_string()),
        "{stderr}"
    );
}

/// Holds `dir/run.lock` as a training process does (another campaign's live run) until the returned process is
/// killed.
fn hold_run_lock(dir: &Path) -> std::process::Child {
    let lock = dir.join("run.lock");
    std::fs::write(&lock, "").unwrap();
    // `-o`: the lock stays with `flock` itself, not its `sleep`, so killing it releases the lock.
    let holder = Command::new("flock")
        .arg("-o")
        .arg(&lock)
        .args(["sleep", "60"])
        .spawn()
        .unwrap();
    // `flock` takes the lock after it starts: wait until it is held.
    let held = || {
        !Command::new("flock")
            .arg("-n")
            .arg(&lock)
            .arg("true")
            .status()
            .unwrap()
            .success()
    };
    let start = std::time::Instant::now();
    while !held() {
        assert!(start.elapsed().as_secs() < 10, "flock never took the lock");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    holder
}

#[test]
fn train_run_leaves_a_run_that_another_process_is_training_alone() {
    // A run directory without a checkpoint yet whose lock another process holds (a campaign started twice): the
    // second call must neither remove the directory nor train into it.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    std::fs::create_dir(&dir).unwrap();
    std::fs::write(dir.join("metrics.csv"), "the live run's\n").unwrap();
    let mut holder = hold_run_lock(&dir);
    let config = repo_path("configs/mlp/hopper.json");
    let mut args = vec!["--config", config.to_str().unwrap()];
    args.extend(TINY_TRAINING);
    let second = train_run(&dir, &args);
    holder.kill().unwrap();
    holder.wait().unwrap();
    assert!(second.status.success(), "{second:?}");
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(
        stderr.contains("being trained by another process"),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("metrics.csv")).unwrap(),
        "the live run's\n"
    );
    assert!(!dir.join("summary.json").exists());

    // Once the holder is gone the same call trains the run afresh.
    let fresh = train_run(&dir, &args);
    assert!(fresh.status.success(), "{fresh:?}");
    assert!(dir.join("summary.json").is_file());
}

/// The ablation studies set their rows beside Table 2's CoordiGraph runs (`table --variant`), so a study run must
/// be the Table 2 run of its agent and seed with only the study's flag flipped (and, without the invariants, the
/// Gram normalisation and torque division that need them): anything else would confound the comparison. Both
/// sides get the same tiny overrides, so only one tiny Table 2 run is trained per case.
#[test]
fn the_study_sweeps_are_the_table2_runs_with_only_their_flag_flipped() {
    let tiny: Vec<String> = TINY_TRAINING
        .chunks(2)
        .map(|pair| pair[1].to_string())
        .collect();
    for (study, env, flag) in [
        ("subequivariance", "hopper", "subequivariant"),
        ("subequivariance", "centipede_four", "subequivariant"),
        ("directionality", "centipede_six", "directionality"),
    ] {
        let tmp = tempfile::tempdir().unwrap();
        let set = TINY_TRAINING.join(" ");
        // Seed 1, a seed the plan must carry through; Table 2's run directories and sweep runs share the name
        // `<env>-<model>-s<seed>`. SET comes after the job runner's own overrides, so its step budget wins.
        let vars = [
            ("ENVS", env),
            ("MODELS", "coordigraph"),
            ("SEEDS", "1"),
            ("SET", set.as_str()),
        ];
        script("table2.sh", &[tmp.path()], &vars);
        let name = format!("{env}-coordigraph-s1");
        let text = std::fs::read_to_string(tmp.path().join(&name).join("config.json")).unwrap();
        let table2: Value = serde_json::from_str(&text).unwrap();

        let file = SweepFile::load(repo_path(&format!("configs/studies/{study}.json"))).unwrap();
        let plan = SweepPlan::from_file(&file).unwrap();
        let index = plan
            .runs
            .iter()
            .position(|run| run.name == name)
            .unwrap_or_else(|| panic!("{study}: no run {name}"));
        let config = plan.config(index).unwrap();
        let mut ablated: Value = serde_json::from_str(&config.to_json_pretty()).unwrap();
        apply_overrides(&mut ablated, &tiny).unwrap();

        assert_eq!(
            table2["policy"][flag], true,
            "{study}: Table 2's runs keep {flag}"
        );
        assert_eq!(
            ablated["policy"][flag], false,
            "{study}: the study turns {flag} off"
        );
        ablated["policy"][flag] = Value::Bool(true);
        if study == "subequivariance" {
            // SGRL's Gram normalisation and its torque division need the Gram matrix: the ablation drops both
            // with the invariants (`gram_norm: input` and `torque_scale: raw`, the defaults, which the resolved
            // config leaves out). The Centipedes' Table 2 runs divide the torques, Hopper's do not.
            assert_eq!(table2["policy"]["gram_norm"], "output", "{study}");
            assert_eq!(ablated["policy"].get("gram_norm"), None, "{study}");
            ablated["policy"]["gram_norm"] = table2["policy"]["gram_norm"].clone();
            let divides = env.starts_with("centipede");
            assert_eq!(
                table2["policy"].get("torque_scale").and_then(Value::as_str),
                divides.then_some("gram"),
                "{study} {env}"
            );
            assert_eq!(ablated["policy"].get("torque_scale"), None, "{study}");
            if divides {
                ablated["policy"]["torque_scale"] = table2["policy"]["torque_scale"].clone();
            }
        }
        assert_eq!(
            ablated, table2,
            "{study}: the study's {name} differs from Table 2's run in more than policy.{flag}"
        );
    }
}

#[test]
fn table2_trains_every_model_and_seed_at_the_benchmark_size_and_prints_the_statistics() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("table2");
    let records = tmp.path().join("records");
    // TINY_TRAINING's overrides, except the step budget, which the script sets from STEPS.
    let set = TINY_TRAINING[2..].join(" ");
    let vars = [
        ("ENVS", "hopper"),
        ("SEEDS", "0 1"),
        ("STEPS", "32"),
        ("SET", set.as_str()),
        ("ARCHIVE", records.to_str().unwrap()),
    ];
    let table = script("table2.sh", &[&out], &vars);
    check_trained_runs(&out, &records, &table, "hopper", 0..2, |model, config| {
        if model != "mlp" {
            // The benchmark size the job runner sets for both graph policies.
            assert_eq!(config["policy"]["hidden"], 64, "{model}");
            assert_eq!(config["policy"]["node_hidden"], 32, "{model}");
        }
    });
    // --stats and --diagnostics: the per-cell statistics and the update-size rows.
    assert!(table.contains("| agent | model | n | mean |"), "{table}");
    assert!(table.contains("CoordiGraph mean KL"), "{table}");
    assert!(table.contains("paper"), "{table}");
    // A rerun trains nothing, and another campaign's unfinished run in the same directory (here a run
    // directory without its summary) is left out of the closing table instead of failing the script.
    let unfinished = out.join("walker2d-mlp-s0");
    std::fs::create_dir_all(&unfinished).unwrap();
    std::fs::copy(
        out.join("hopper-mlp-s0/config.json"),
        unfinished.join("config.json"),
    )
    .unwrap();
    let log = out.join("hopper-coordigraph-s1.log");
    let before = std::fs::read_to_string(&log).unwrap();
    let rerun = script("table2.sh", &[&out], &vars);
    assert_eq!(std::fs::read_to_string(&log).unwrap(), before);
    assert!(rerun.contains("| agent | model | n | mean |"), "{rerun}");
    assert!(!rerun.contains("walker2d"), "{rerun}");
}

#[test]
fn direction_trains_random_headings_evaluates_each_heading_and_tables_the_zero_shot_view() {
    let tmp = tempfile::tempdir().unwrap();
    let set = TINY_TRAINING[2..].join(" ");
    let table2 = tmp.path().join("table2");
    let table2_records = tmp.path().join("table2-records");
    let small = [
        ("ENVS", "centipede_four"),
        ("SEEDS", "0"),
        ("STEPS", "32"),
        ("SET", set.as_str()),
    ];
    let gallery = tmp.path().join("gallery");
    let mut vars = small.to_vec();
    vars.retain(|(key, _)| *key != "SEEDS");
    vars.push(("SEEDS", "0 3"));
    vars.push(("ARCHIVE", table2_records.to_str().unwrap()));
    vars.push(("GALLERY", gallery.to_str().unwrap()));
    script("table2.sh", &[&table2], &vars);
    // Table 2's campaign evaluates each of these runs, of every seed, at the four headings as it finishes, into
    // the run and its record, and renders CoordiGraph's seed-0 run (only) into the gallery.
    for model in ["coordigraph", "nervenet", "mlp"] {
        for seed in [0, 3] {
            let name = format!("centipede_four-{model}-s{seed}");
            let headings = HeadingsRecord::load(&table2.join(&name)).unwrap();
            assert_eq!(headings.degrees(), [0.0, 90.0, 180.0, 270.0], "{name}");
            assert_eq!(
                HeadingsRecord::load(&table2_records.join(&name)).unwrap(),
                headings
            );
        }
    }
    assert!(gallery.join("centipede_four-coordigraph-s0.gif").is_file());
    assert!(!gallery.join("centipede_four-nervenet-s0.gif").exists());
    assert!(!gallery.join("centipede_four-coordigraph-s3.gif").exists());

    let out = tmp.path().join("direction");
    let records = tmp.path().join("records");
    let mut vars = small.to_vec();
    vars.extend([
        ("TABLE2", table2.to_str().unwrap()),
        ("ARCHIVE", records.to_str().unwrap()),
        ("TABLE2_ARCHIVE", table2_records.to_str().unwrap()),
    ]);
    let table = script("direction.sh", &[&out], &vars);
    for (model, name) in [
        ("coordigraph", "CoordiGraph"),
        ("nervenet", "Traditional graph"),
        ("mlp", "MLP"),
    ] {
        let run = out.join(format!("centipede_four-{model}-random-s0"));
        let config: Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap())
                .unwrap();
        assert_eq!(config["env"]["settings"]["direction"], "random", "{model}");
        assert_eq!(config["env"]["settings"]["initial_yaw"], "match", "{model}");
        assert_eq!(config["ppo"]["num_steps"], 16, "SET did not reach the run");
        for (run, label, archive) in [
            (run, format!("{name} (direction=random)"), &records),
            (
                table2.join(format!("centipede_four-{model}-s0")),
                name.to_string(),
                &table2_records,
            ),
        ] {
            let headings = HeadingsRecord::load(&run).unwrap();
            assert_eq!(headings.degrees(), [0.0, 90.0, 180.0, 270.0]);
            assert_eq!((headings.episodes, headings.deterministic), (10, true));
            // The record is completed with the evaluation.
            let name = run.file_name().unwrap();
            assert_eq!(HeadingsRecord::load(&archive.join(name)).unwrap(), headings);
            let cells: String = headings
                .headings
                .iter()
                .map(|h| format!(" {:.1} ± 0.0 |", h.mean))
                .collect();
            let row = format!("| centipede_four | {label} | s0 |{cells}");
            assert!(table.contains(&row), "{row} missing from:\n{table}");
        }
    }
    // A rerun trains and evaluates nothing.
    let saved = out.join("centipede_four-mlp-random-s0/headings.json");
    let before = std::fs::metadata(&saved).unwrap().modified().unwrap();
    let rerun = script("direction.sh", &[&out], &vars);
    assert!(
        rerun.starts_with("| agent | model |") && table.ends_with(&rerun),
        "{rerun}"
    );
    assert_eq!(
        std::fs::metadata(&saved).unwrap().modified().unwrap(),
        before
    );
    // Once Table 2's run directories are gone, their evaluated records give the same zero-shot rows, and once
    // the study's own are gone too, so do its records.
    std::fs::remove_dir_all(&table2).unwrap();
    assert_eq!(script("direction.sh", &[&out], &vars), rerun);
    std::fs::remove_dir_all(&out).unwrap();
    assert_eq!(script("direction.sh", &[&out], &vars), rerun);
}

/// A direction-study run is evaluated at the four headings as soon as it finishes and its record gets the
/// evaluation at once: a record has no checkpoint, so a campaign that stops before its last job (here: a job
/// that fails) must not leave the runs it finished without `headings.json`.
#[test]
fn direction_evaluates_each_run_as_it_finishes_so_a_stopped_campaign_keeps_its_evaluations() {
    let tmp = tempfile::tempdir().unwrap();
    let set = TINY_TRAINING[2..].join(" ");
    let out = tmp.path().join("direction");
    let records = tmp.path().join("records");
    let table2 = tmp.path().join("table2");
    let vars = [
        ("ENVS", "centipede_four"),
        ("SEEDS", "0"),
        ("STEPS", "32"),
        ("SET", set.as_str()),
        ("JOBS", "1"),
        // No configs/no-such-model: its job fails after the MLP's has finished.
        ("MODELS", "mlp no-such-model"),
        ("ARCHIVE", records.to_str().unwrap()),
        ("TABLE2", table2.to_str().unwrap()),
    ];
    let stopped = run_script("direction.sh", &[&out], &vars);
    assert!(!stopped.status.success(), "{stopped:?}");
    let name = "centipede_four-mlp-random-s0";
    let headings = HeadingsRecord::load(&out.join(name)).unwrap();
    assert_eq!(headings.degrees(), [0.0, 90.0, 180.0, 270.0]);
    assert_eq!(HeadingsRecord::load(&records.join(name)).unwrap(), headings);

    // Two campaigns share the study's jobs: a run that another one is still training (its lock held, no
    // summary yet) is neither trained again nor evaluated half-trained; the table leaves it out with a note.
    let live = out.join("centipede_four-nervenet-random-s0");
    std::fs::create_dir(&live).unwrap();
    let mut holder = hold_run_lock(&live);
    let mut vars = vars.to_vec();
    vars.retain(|(key, _)| *key != "MODELS");
    vars.push(("MODELS", "mlp nervenet"));
    let shared = run_script("direction.sh", &[&out], &vars);
    holder.kill().unwrap();
    holder.wait().unwrap();
    assert!(shared.status.success(), "{shared:?}");
    let (table, notes) = (
        String::from_utf8_lossy(&shared.stdout),
        String::from_utf8_lossy(&shared.stderr),
    );
    assert!(
        table.contains("| centipede_four | MLP (direction=random) | s0 |"),
        "{table}"
    );
    assert!(!table.contains("Traditional graph"), "{table}");
    assert!(notes.contains("has not finished"), "{notes}");
    assert!(!live.join("headings.json").exists() && !live.join("config.json").exists());
}

/// `xargs -L` joins a line that ends in a blank with the next one; the job runner strips trailing blanks, so
/// each line is one run however it ends (table2.sh once wrote a blank after every line when SET was empty).
/// A `STOP` file in the run directory stops it starting further jobs.
#[test]
fn run_jobs_runs_each_line_even_when_lines_end_in_blanks_and_stops_starting_them_at_a_stop_file() {
    let tmp = tempfile::tempdir().unwrap();
    let set = TINY_TRAINING[2..].join(" ");
    let jobs = tmp.path().join("jobs");
    std::fs::write(
        &jobs,
        format!("# a comment \nfirst mlp hopper 0 {set} \n\nsecond mlp hopper 1 {set}\t\n"),
    )
    .unwrap();
    let out = tmp.path().join("runs");
    script("run_jobs.sh", &[&jobs, &out], &[("STEPS", "32")]);
    for (name, seed) in [("first", 0), ("second", 1)] {
        let run = out.join(name);
        let config: Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap())
                .unwrap();
        assert_eq!(config["run"]["seed"], seed, "{name}");
        final_return(&run);
    }

    // OUT/STOP: no further job starts; removed, the same command goes on where it stopped.
    std::fs::write(
        &jobs,
        format!(
            "{}third mlp hopper 2 {set}\n",
            std::fs::read_to_string(&jobs).unwrap()
        ),
    )
    .unwrap();
    std::fs::write(out.join("STOP"), "").unwrap();
    let stopped = run_script("run_jobs.sh", &[&jobs, &out], &[("STEPS", "32")]);
    assert!(stopped.status.success(), "{stopped:?}");
    assert!(!out.join("third").exists());
    let note = String::from_utf8_lossy(&stopped.stderr);
    assert!(
        note.contains("not starting third") && note.contains("STOP"),
        "{note}"
    );
    std::fs::remove_file(out.join("STOP")).unwrap();
    script("run_jobs.sh", &[&jobs, &out], &[("STEPS", "32")]);
    final_return(&out.join("third"));
}

/// The tuning job files still train what their committed records hold: every line resolves to a valid config
/// (the agent's shipped config, run_jobs.sh's benchmark size and budget, the line's overrides), and every line
/// with a record under `results/tuning/*/` resolves to the record's env, policy and PPO sections. The shipped
/// configs move on (they took the fair comparison's settings), so a line must name every key in which its record
/// differs from them.
#[test]
fn tuning_job_lines_resolve_to_their_records_configs() {
    use coordigraph::run::TrainConfig;
    let sections = |config: &TrainConfig| {
        let value = serde_json::to_value(config).unwrap();
        (
            value["env"].clone(),
            value["policy"].clone(),
            value["ppo"].clone(),
        )
    };
    // run_jobs.sh's size overrides of each model (lib.sh's `job_size`), as `KEY=VALUE` overrides.
    let size = |model: &str| -> Vec<String> {
        let out = Command::new("bash")
            .arg("-c")
            .arg(format!(
                "source '{}' && job_size {model}",
                repo_path("scripts/experiments/lib.sh").display()
            ))
            .output()
            .unwrap();
        assert!(out.status.success(), "job_size {model}: {out:?}");
        String::from_utf8(out.stdout)
            .unwrap()
            .split_whitespace()
            .filter(|w| *w != "--set")
            .map(str::to_string)
            .collect()
    };
    let sizes: std::collections::HashMap<&str, Vec<String>> = ["mlp", "nervenet", "coordigraph"]
        .into_iter()
        .map(|model| (model, size(model)))
        .collect();
    let mut checked = 0;
    for entry in std::fs::read_dir(repo_path("scripts/experiments/tuning")).unwrap() {
        let file = entry.unwrap().path();
        for line in std::fs::read_to_string(&file).unwrap().lines() {
            let words: Vec<&str> = line.split_whitespace().collect();
            if words.is_empty() || words[0].starts_with('#') {
                continue;
            }
            let (name, model, env) = (words[0], words[1], words[2]);
            let records: Vec<_> = std::fs::read_dir(repo_path("results/tuning"))
                .unwrap()
                .map(|group| group.unwrap().path().join(name).join("config.json"))
                .filter(|path| path.is_file())
                .collect();
            let mut overrides = sizes[model].clone();
            overrides.push("ppo.total_steps=300000".into());
            overrides.extend(
                words[4..]
                    .iter()
                    .filter(|w| **w != "--set")
                    .map(|w| w.to_string()),
            );
            let resolved = TrainConfig::from_file(
                repo_path(&format!("configs/{model}/{env}.json")),
                &overrides,
            )
            .unwrap_or_else(|e| panic!("{}: {name}: {e}", file.display()));
            // A line without a record yet (still to be trained) is only checked to resolve.
            for record in records {
                let recorded = TrainConfig::from_file(&record, &[]).unwrap();
                assert_eq!(
                    sections(&resolved),
                    sections(&recorded),
                    "{}: the line {name} no longer trains {}",
                    file.display(),
                    record.display()
                );
                checked += 1;
            }
        }
    }
    assert!(checked >= 20, "only {checked} tuning records checked");
}

/// `scripts/bench/speedup.sh` (issue 23's before/after training rate) refuses bad input before it builds or
/// times anything, with exit status 2 and a message naming the problem.
#[test]
fn speedup_refuses_bad_input_and_names_it() {
    let cases: [(&[&str], &str); 5] = [
        (
            &["--rounds", "0", "configs/coordigraph/hopper.json"],
            "take a positive integer, got '0'",
        ),
        (
            &[
                "--base",
                "no-such-commit",
                "configs/coordigraph/hopper.json",
            ],
            "'no-such-commit' is not a commit of this repository",
        ),
        (
            &["--base", "HEAD", "configs/coordigraph/no_such_agent.json"],
            "configs/coordigraph/no_such_agent.json is not a file of HEAD",
        ),
        (&["--frobnicate"], "unknown option --frobnicate"),
        (&[], "name at least one config"),
    ];
    for (args, message) in cases {
        let out = Command::new("bash")
            .arg(repo_path("scripts/bench/speedup.sh"))
            .args(args)
            .output()
            .expect("run bash");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(message), "{args:?}: {stderr}");
    }
}
