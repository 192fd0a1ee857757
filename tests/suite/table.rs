//! `coordigraph table`: the paper's Table 2 shape from run summaries.

use std::process::Command;

use coordigraph::report::stats::Bootstrap;
use coordigraph::report::table::{render, table_of, TableFormat, TableOptions};
use coordigraph::run::RunSummary;

fn summary(env: &str, policy: &str, seed: u64, ret: f64) -> RunSummary {
    RunSummary {
        run_dir: format!("runs/{env}-{policy}-{seed}").into(),
        env: env.into(),
        policy: policy.into(),
        seed,
        iterations: 1,
        global_step: 2048,
        final_return_mean: ret,
        final_return_std: 0.0,
        final_returns: vec![ret],
        steps_per_second: 1.0,
    }
}

fn md(runs: &[RunSummary]) -> String {
    render(runs, &TableOptions::new(TableFormat::Md)).unwrap()
}

#[test]
fn rows_per_seed_and_a_mean_row_per_model_columns_in_paper_order() {
    let runs = [
        summary("walker2d", "mlp", 1, 300.0),
        summary("hopper", "mlp", 0, 100.0),
        summary("hopper", "mlp", 1, 200.0),
        summary("centipede_four", "mlp", 0, 50.0),
    ];
    let md = md(&runs);
    let lines: Vec<&str> = md.lines().collect();
    // Table 2's column order: Centipede-Four, Humanoid, HalfCheetah, Centipede-Six, Walker2D, Hopper, Centipede-Ten.
    assert_eq!(
        lines[0], "| model | centipede_four | walker2d | hopper |",
        "{md}"
    );
    assert_eq!(
        lines[2], "| MLP run 1 | 50.0 (s0) | 300.0 (s1) | 100.0 (s0) |",
        "{md}"
    );
    assert_eq!(lines[3], "| MLP run 2 |  |  | 200.0 (s1) |", "{md}");
    assert_eq!(
        lines[4], "| MLP mean ± std | 50.0 ± 0.0 | 300.0 ± 0.0 | 150.0 ± 50.0 |",
        "{md}"
    );
    assert_eq!(lines.len(), 5, "{md}");
    let csv = render(&runs, &TableOptions::new(TableFormat::Csv)).unwrap();
    assert!(
        csv.starts_with("model,centipede_four,walker2d,hopper\n"),
        "{csv}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&render(&runs, &TableOptions::new(TableFormat::Json)).unwrap())
            .unwrap();
    assert_eq!(json["mlp"]["hopper"]["mean"], 150.0);
    assert!(json["mlp"]["hopper"].get("paper").is_none());
}

#[test]
fn without_run_rows_each_mean_says_how_many_runs_it_averages() {
    let runs = [
        summary("hopper", "coordigraph", 0, 100.0),
        summary("hopper", "coordigraph", 1, 300.0),
        summary("centipede_four", "coordigraph", 0, 50.0),
        summary("hopper", "mlp", 3, 20.0),
    ];
    let options = TableOptions {
        paper: true,
        runs: false,
        ..TableOptions::new(TableFormat::Md)
    };
    let md = render(&runs, &options).unwrap();
    assert!(!md.contains(" run 1 "), "{md}");
    let lines: Vec<&str> = md.lines().collect();
    assert_eq!(
        lines[2], "| CoordiGraph mean ± std (runs) | 50.0 ± 0.0 (1) | 200.0 ± 100.0 (2) |",
        "{md}"
    );
    assert_eq!(
        lines[3], "| CoordiGraph paper (mean of 5) | 5850 | 3599 |",
        "{md}"
    );
    assert_eq!(
        lines[4], "| CoordiGraph ours / paper | 0.01 | 0.06 |",
        "{md}"
    );
    assert_eq!(
        lines[5], "| Traditional graph paper (mean of 5) | 3969 | 2671 |",
        "{md}"
    );
    assert_eq!(
        lines[6], "| MLP mean ± std (runs) |  | 20.0 ± 0.0 (1) |",
        "{md}"
    );
    assert_eq!(lines.len(), 7, "{md}");
    let csv = render(
        &runs,
        &TableOptions {
            format: TableFormat::Csv,
            ..options.clone()
        },
    )
    .unwrap();
    assert_eq!(csv.lines().count(), 6, "{csv}");
    // JSON always carries every run, so the option would be ignored there: it is refused instead.
    let error = render(
        &runs,
        &TableOptions {
            format: TableFormat::Json,
            ..options
        },
    )
    .unwrap_err()
    .to_string();
    assert!(error.contains("--no-runs with --format json"), "{error}");
}

#[test]
fn models_come_in_the_paper_order_with_a_row_per_seed() {
    let runs = [
        summary("hopper", "mlp", 0, 100.0),
        summary("hopper", "nervenet", 0, 200.0),
        summary("hopper", "coordigraph", 4, 300.0),
        summary("hopper", "coordigraph", 2, 500.0),
    ];
    let md = md(&runs);
    let labels: Vec<&str> = md
        .lines()
        .skip(2)
        .map(|l| l.split(" | ").next().unwrap().trim_start_matches("| "))
        .collect();
    assert_eq!(
        labels,
        [
            "CoordiGraph run 1",
            "CoordiGraph run 2",
            "CoordiGraph mean ± std",
            "Traditional graph run 1",
            "Traditional graph mean ± std",
            "MLP run 1",
            "MLP mean ± std"
        ],
        "{md}"
    );
    assert!(md.contains("| CoordiGraph run 1 | 500.0 (s2) |"), "{md}");
    assert!(
        md.contains("| CoordiGraph mean ± std | 400.0 ± 100.0 |"),
        "{md}"
    );
}

#[test]
fn paper_numbers_sit_beside_ours() {
    let runs = [
        summary("hopper", "coordigraph", 0, 3599.0 / 2.0),
        summary("centipede_four", "mlp", 0, 10.0),
    ];
    let options = TableOptions {
        format: TableFormat::Md,
        paper: true,
        ..TableOptions::new(TableFormat::Md)
    };
    let md = render(&runs, &options).unwrap();
    let lines: Vec<&str> = md.lines().collect();
    assert_eq!(lines[0], "| model | centipede_four | hopper |", "{md}");
    assert_eq!(
        lines[3], "| CoordiGraph mean ± std |  | 1799.5 ± 0.0 |",
        "{md}"
    );
    assert_eq!(
        lines[4], "| CoordiGraph paper (mean of 5) | 5850 | 3599 |",
        "{md}"
    );
    assert_eq!(lines[5], "| CoordiGraph ours / paper |  | 0.50 |", "{md}");
    // No traditional-graph runs: the paper's row still shows, for comparison.
    assert_eq!(
        lines[6], "| Traditional graph paper (mean of 5) | 3969 | 2671 |",
        "{md}"
    );
    assert_eq!(lines[7], "| MLP run 1 | 10.0 (s0) |  |", "{md}");
    assert_eq!(lines.len(), 9, "the paper has no MLP row:\n{md}");
    let json: serde_json::Value = serde_json::from_str(
        &render(
            &runs,
            &TableOptions {
                format: TableFormat::Json,
                paper: true,
                ..TableOptions::new(TableFormat::Json)
            },
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(json["coordigraph"]["hopper"]["paper"], 3599.0);
    assert_eq!(json["nervenet"]["centipede_four"]["paper"], 3969.0);
    assert!(json["mlp"]["centipede_four"].get("paper").is_none());
}

#[test]
fn two_runs_in_one_slot_are_refused() {
    let mut twin = summary("hopper", "mlp", 0, 1.0);
    twin.run_dir = "runs/other".into();
    let error = render(
        &[summary("hopper", "mlp", 0, 2.0), twin],
        &TableOptions::new(TableFormat::Md),
    )
    .unwrap_err()
    .to_string();
    assert!(
        error.contains("two mlp runs on hopper with seed 0: runs/hopper-mlp-0 and runs/other"),
        "{error}"
    );
}

#[test]
fn a_directory_without_a_finished_run_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let output = Command::new(env!("CARGO_BIN_EXE_coordigraph"))
        .args(["table", tmp.path().to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains(&*tmp.path().to_string_lossy()) && stderr.contains("summary.json"),
        "{stderr}"
    );
}

/// A finished run directory with just what `table` reads: summary.json and config.json.
fn run_dir(
    root: &std::path::Path,
    env: &str,
    seed: u64,
    ret: f64,
    subequivariant: bool,
) -> std::path::PathBuf {
    let dir = root.join(format!("{env}-{seed}-{subequivariant}"));
    std::fs::create_dir_all(&dir).unwrap();
    let mut s = summary(env, "coordigraph", seed, ret);
    s.run_dir = dir.clone();
    std::fs::write(dir.join("summary.json"), serde_json::to_string(&s).unwrap()).unwrap();
    let config =
        serde_json::json!({"policy": {"kind": "coordigraph", "subequivariant": subequivariant}});
    std::fs::write(dir.join("config.json"), config.to_string()).unwrap();
    dir
}

#[test]
fn variant_keys_give_an_ablation_rows_of_its_own() {
    let tmp = tempfile::tempdir().unwrap();
    let dirs = [
        run_dir(tmp.path(), "hopper", 0, 100.0, true),
        run_dir(tmp.path(), "hopper", 0, 40.0, false),
        run_dir(tmp.path(), "hopper", 1, 60.0, false),
    ];
    let options = TableOptions::new(TableFormat::Md);
    // Without the key the same (model, agent, seed) slot is filled twice.
    let error = table_of(&dirs, &options, &[]).unwrap_err().to_string();
    assert!(error.contains("--variant"), "{error}");
    let md = table_of(&dirs, &options, &["policy.subequivariant".into()]).unwrap();
    let lines: Vec<&str> = md.lines().collect();
    assert_eq!(
        lines[2], "| CoordiGraph (subequivariant=false) run 1 | 40.0 (s0) |",
        "{md}"
    );
    assert_eq!(
        lines[3], "| CoordiGraph (subequivariant=false) run 2 | 60.0 (s1) |",
        "{md}"
    );
    assert_eq!(
        lines[4], "| CoordiGraph (subequivariant=false) mean ± std | 50.0 ± 10.0 |",
        "{md}"
    );
    assert_eq!(
        lines[5], "| CoordiGraph (subequivariant=true) run 1 | 100.0 (s0) |",
        "{md}"
    );
    let mut with_paper = TableOptions::new(TableFormat::Md);
    with_paper.paper = true;
    let refused = table_of(&dirs, &with_paper, &["policy.subequivariant".into()])
        .unwrap_err()
        .to_string();
    assert!(
        refused.contains("--paper with --variant") && refused.contains("(subequivariant="),
        "{refused}"
    );
    let typo = table_of(&dirs, &options, &["policy.subequivariance".into()])
        .unwrap_err()
        .to_string();
    assert!(
        typo.contains(
            "--variant policy.subequivariance: none of the 3 runs' config.json has this key"
        ),
        "{typo}"
    );
}

#[test]
fn a_directory_of_runs_stands_for_its_finished_ones() {
    let tmp = tempfile::tempdir().unwrap();
    let records = tmp.path().join("records");
    let dirs = [
        run_dir(&records, "hopper", 1, 60.0, false),
        run_dir(&records, "hopper", 0, 40.0, false),
    ];
    // A run still training: config.json but no summary.json yet.
    let training = records.join("hopper-2-false");
    std::fs::create_dir_all(&training).unwrap();
    std::fs::write(training.join("config.json"), "{}").unwrap();
    std::fs::write(records.join("hopper-2-false.log"), "").unwrap();
    let table = |args: &[&std::path::Path]| {
        let output = Command::new(env!("CARGO_BIN_EXE_coordigraph"))
            .arg("table")
            .args(args)
            .output()
            .unwrap();
        assert!(output.status.success(), "{output:?}");
        (
            String::from_utf8(output.stdout).unwrap(),
            String::from_utf8(output.stderr).unwrap(),
        )
    };
    let (listed, quiet) = table(&[&dirs[0], &dirs[1]]);
    assert!(quiet.is_empty(), "{quiet}");
    let (expanded, note) = table(&[&records]);
    assert_eq!(expanded, listed);
    assert!(listed.contains("| 50.0 ± 10.0 |"), "{listed}");
    assert!(
        note.contains(&format!("{}: 1 of 3 runs not finished", records.display())),
        "{note}"
    );
}

/// A finished run directory of any policy, with just the summary.json that `table` reads.
fn policy_run_dir(
    root: &std::path::Path,
    env: &str,
    policy: &str,
    seed: u64,
    ret: f64,
) -> std::path::PathBuf {
    let dir = root.join(format!("{env}-{policy}-{seed}"));
    std::fs::create_dir_all(&dir).unwrap();
    let mut s = summary(env, policy, seed, ret);
    s.run_dir = dir.clone();
    std::fs::write(dir.join("summary.json"), serde_json::to_string(&s).unwrap()).unwrap();
    dir
}

/// Hopper: CoordiGraph 1000 2000 3000 4000 10000, traditional graph 500 1500 2500 3500. Walker2d: CoordiGraph
/// 3586 and 7172 (1 and 2 × the paper's traditional-graph mean), traditional graph one run of 3586.
fn stats_runs(root: &std::path::Path) -> std::path::PathBuf {
    let records = root.join("records");
    for (seed, ret) in [1000.0, 2000.0, 3000.0, 4000.0, 10000.0].iter().enumerate() {
        policy_run_dir(&records, "hopper", "coordigraph", seed as u64, *ret);
    }
    for (seed, ret) in [500.0, 1500.0, 2500.0, 3500.0].iter().enumerate() {
        policy_run_dir(&records, "hopper", "nervenet", seed as u64, *ret);
    }
    policy_run_dir(&records, "walker2d", "coordigraph", 0, 3586.0);
    policy_run_dir(&records, "walker2d", "coordigraph", 1, 7172.0);
    policy_run_dir(&records, "walker2d", "nervenet", 0, 3586.0);
    records
}

fn table_cli(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_coordigraph"))
        .arg("table")
        .args(args)
        .output()
        .unwrap()
}

fn stdout_of(output: &std::process::Output) -> String {
    assert!(output.status.success(), "{output:?}");
    String::from_utf8(output.stdout.clone()).unwrap()
}

fn stderr_of_failure(output: &std::process::Output) -> String {
    assert!(!output.status.success(), "should fail: {output:?}");
    String::from_utf8(output.stderr.clone()).unwrap()
}

#[test]
fn stats_in_json_cells_aggregates_and_improvement() {
    let tmp = tempfile::tempdir().unwrap();
    let records = stats_runs(tmp.path());
    let dir = records.to_str().unwrap();
    let text = stdout_of(&table_cli(&[
        dir,
        "--stats",
        "--format",
        "json",
        "--bootstrap",
        "2000",
        "--seed",
        "3",
    ]));
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    // The table itself, as without --stats.
    assert_eq!(json["table"]["coordigraph"]["hopper"]["mean"], 4000.0);
    assert_eq!(json["bootstrap"]["resamples"], 2000);
    assert_eq!(json["bootstrap"]["seed"], 3);
    let stats = json["stats"].as_array().unwrap();
    let find = |env: &str, model: &str| {
        stats
            .iter()
            .find(|s| s["env"] == env && s["model"] == model)
            .unwrap_or_else(|| panic!("no {model} on {env} in {text}"))
    };
    let cell = find("hopper", "CoordiGraph");
    assert_eq!(cell["n"], 5);
    assert_eq!(cell["mean"], 4000.0);
    assert_eq!(cell["median"], 3000.0);
    // IQM of five runs: one cut from each end, (2000 + 3000 + 4000) / 3.
    assert_eq!(cell["iqm"], 3000.0);
    // Sample std: sqrt((9 + 4 + 1 + 0 + 36) · 10⁶ / 4).
    assert!((cell["std"].as_f64().unwrap() - 12.5e6f64.sqrt()).abs() < 1e-9);
    let ci = cell["iqm_ci"].as_array().unwrap();
    let (low, high) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    assert!(
        (1000.0..=3000.0).contains(&low) && (3000.0..=10000.0).contains(&high),
        "{cell}"
    );
    assert!(cell.get("note").is_none(), "{cell}");
    assert_eq!(find("hopper", "Traditional graph")["iqm"], 2000.0);
    let single = find("walker2d", "Traditional graph");
    assert_eq!(single["n"], 1);
    assert_eq!(single["mean"], 3586.0);
    assert!(
        single["std"].is_null() && single["iqm_ci"].is_null(),
        "{single}"
    );
    assert!(
        single["note"].as_str().unwrap().contains("1 run"),
        "{single}"
    );

    // Across agents: scores over the paper's traditional-graph means (hopper 2671, walker2d 3586).
    assert_eq!(json["normalisation"]["means"]["hopper"], 2671.0);
    assert_eq!(json["normalisation"]["means"]["walker2d"], 3586.0);
    assert!(json["normalisation"]["by"]
        .as_str()
        .unwrap()
        .contains("traditional-graph"));
    // CoordiGraph pools 1000..10000 / 2671 and 1, 2: seven runs, one cut from each end.
    let all = find("all", "CoordiGraph");
    assert_eq!(all["n"], 7);
    assert_eq!(all["normalised"], true);
    let expected = (9000.0 / 2671.0 + 1.0 + 2.0) / 5.0;
    assert!(
        (all["iqm"].as_f64().unwrap() - expected).abs() < 1e-12,
        "{all}"
    );
    assert_eq!(all["iqm_ci"].as_array().unwrap().len(), 2);
    // The traditional graph's single walker2d run is left out: hopper alone.
    let all_nervenet = find("all", "Traditional graph");
    assert_eq!(all_nervenet["n"], 4);
    assert_eq!(all_nervenet["envs"], serde_json::json!(["hopper"]));

    // P(CoordiGraph > traditional graph) on hopper: 1 + 2 + 3 + 4 + 4 of 20 pairs; walker2d has too few runs.
    let improvement = json["improvement"].as_array().unwrap();
    assert_eq!(improvement.len(), 2, "{text}");
    for (entry, env) in improvement.iter().zip(["hopper", "all"]) {
        assert_eq!(entry["a"], "CoordiGraph");
        assert_eq!(entry["b"], "Traditional graph");
        assert_eq!(entry["env"], env);
        assert_eq!(entry["p"], 0.7);
        let ci = entry["ci"].as_array().unwrap();
        assert!(ci[0].as_f64().unwrap() <= 0.7 && 0.7 <= ci[1].as_f64().unwrap());
    }
    let notes = json["notes"].to_string();
    assert!(
        notes.contains("Traditional graph on walker2d: 1 run"),
        "{notes}"
    );
    // The cells of 2-4 runs are named as too few for their intervals; CoordiGraph's five hopper runs are not.
    assert!(
        notes.contains(
            "fewer than 5 runs: CoordiGraph on walker2d (2), Traditional graph on hopper (4);"
        ),
        "{notes}"
    );

    // Reproducible: the same seed prints the same intervals, another seed others.
    let again = stdout_of(&table_cli(&[
        dir,
        "--stats",
        "--format",
        "json",
        "--bootstrap",
        "2000",
        "--seed",
        "3",
    ]));
    assert_eq!(again, text);
    let other = stdout_of(&table_cli(&[
        dir,
        "--stats",
        "--format",
        "json",
        "--bootstrap",
        "2000",
        "--seed",
        "4",
    ]));
    assert_ne!(other, text);
}

#[test]
fn stats_in_markdown_follow_the_table() {
    let tmp = tempfile::tempdir().unwrap();
    let records = stats_runs(tmp.path());
    let md = stdout_of(&table_cli(&[
        records.to_str().unwrap(),
        "--stats",
        "--bootstrap",
        "1000",
    ]));
    // The table first, unchanged.
    assert!(md.starts_with("| model | walker2d | hopper |\n"), "{md}");
    assert!(
        md.contains("| CoordiGraph mean ± std | 5379.0 ± 1793.0 | 4000.0 ± 3162.3 |"),
        "{md}"
    );
    assert!(md.contains("1000 resamples, seed 0"), "{md}");
    assert!(
        md.contains("| hopper | CoordiGraph | 5 | 4000.0 | 3535.5 | 3000.0 | 3000.0 | ["),
        "{md}"
    );
    assert!(
        md.contains(
            "| walker2d | Traditional graph | 1 | 3586.0 |  | 3586.0 | 3586.0 | 1 run: no std, interval or \
             comparison (at least 2 runs needed) |"
        ),
        "{md}"
    );
    assert!(
        md.contains(
            "Normalised: each run's score divided by the paper's Table 2 traditional-graph (NerveNet) mean on \
             its agent (hopper 2671, walker2d 3586)"
        ),
        "{md}"
    );
    assert!(md.contains("| CoordiGraph | 2 | 7 |"), "{md}");
    assert!(
        md.contains("| CoordiGraph | Traditional graph | hopper | 0.700 | ["),
        "{md}"
    );
    assert!(
        md.contains("| CoordiGraph | Traditional graph | all (1 agent) | 0.700 | ["),
        "{md}"
    );
    assert!(md.contains("\nNotes:\n- "), "{md}");
}

#[test]
fn stats_refuse_bad_settings_with_a_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let records = stats_runs(tmp.path());
    let dir = records.to_str().unwrap();
    let error = stderr_of_failure(&table_cli(&[dir, "--stats", "--bootstrap", "0"]));
    assert!(
        error.contains("--bootstrap: 0 bootstrap resamples") && error.contains("at least 100"),
        "{error}"
    );
    let error = stderr_of_failure(&table_cli(&[dir, "--bootstrap", "500"]));
    assert!(
        error.contains("--stats"),
        "--bootstrap needs --stats: {error}"
    );
    let error = stderr_of_failure(&table_cli(&[dir, "--stats", "--format", "csv"]));
    assert!(
        error.contains("--stats with --format csv") && error.contains("--format json"),
        "{error}"
    );
}

#[test]
fn stats_of_single_runs_are_notes_not_failures() {
    let runs = [
        summary("hopper", "coordigraph", 0, 3000.0),
        summary("hopper", "nervenet", 0, 2000.0),
        summary("centipede_eight", "mlp", 0, 5.0),
    ];
    let options = TableOptions {
        stats: Some(Bootstrap::new(100, 0).unwrap()),
        ..TableOptions::new(TableFormat::Json)
    };
    let json: serde_json::Value = serde_json::from_str(&render(&runs, &options).unwrap()).unwrap();
    let stats = json["stats"].as_array().unwrap();
    // Three cells, no aggregate (no model has two runs on an agent), no pair.
    assert_eq!(stats.len(), 3, "{json}");
    assert!(stats
        .iter()
        .all(|s| s["iqm_ci"].is_null() && s["note"].is_string()));
    assert_eq!(json["improvement"], serde_json::json!([]));
    let notes = json["notes"].to_string();
    assert!(
        notes.contains("centipede_eight not in the paper's Table 2"),
        "{notes}"
    );
    assert!(
        notes.contains(
            "CoordiGraph and Traditional graph: no agent where both have at least 2 runs"
        ),
        "{notes}"
    );
    let md = render(
        &runs,
        &TableOptions {
            format: TableFormat::Md,
            ..options
        },
    )
    .unwrap();
    assert!(
        md.contains("| hopper | CoordiGraph | 1 | 3000.0 |  |"),
        "{md}"
    );
    assert!(!md.contains("### Across agents"), "{md}");
}

/// The line `k` lines below the first line of `md` that starts with `prefix`.
fn line_after<'a>(md: &'a str, prefix: &str, k: usize) -> &'a str {
    let lines: Vec<&str> = md.lines().collect();
    let at = lines
        .iter()
        .position(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("no line starts with {prefix:?} in\n{md}"));
    lines[at + k]
}

/// The mean of a column of a metrics.csv, read here without the crate's reader.
fn column_mean(dir: &std::path::Path, column: &str) -> f64 {
    last_rows_mean(dir, column, usize::MAX)
}

/// The mean of a column over the last `last` rows of a metrics.csv (its empty cells left out).
fn last_rows_mean(dir: &std::path::Path, column: &str, last: usize) -> f64 {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at = header.iter().position(|h| *h == column).unwrap();
    let rows: Vec<&str> = lines.collect();
    let values: Vec<f64> = rows[rows.len().saturating_sub(last)..]
        .iter()
        .filter_map(|l| l.split(',').nth(at).filter(|v| !v.is_empty()))
        .map(|v| v.parse().unwrap())
        .collect();
    values.iter().sum::<f64>() / values.len() as f64
}

#[test]
fn metric_rows_average_a_column_over_each_runs_iterations_or_its_last_ones() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("results/evidence");
    let runs: Vec<std::path::PathBuf> = ["hopper-coordigraph-s0", "hopper-coordigraph-s1"]
        .iter()
        .map(|name| root.join(name))
        .collect();
    let args: Vec<&str> = runs.iter().map(|r| r.to_str().unwrap()).collect();
    let cli = |extra: &[&str]| stdout_of(&table_cli(&[&args[..], extra].concat()));

    let all = (column_mean(&runs[0], "mean_log_std") + column_mean(&runs[1], "mean_log_std")) / 2.0;
    let md = cli(&["--metric", "mean_log_std", "--metric", "explained_variance"]);
    assert_eq!(
        line_after(&md, "| CoordiGraph mean ± std", 1),
        format!("| CoordiGraph mean_log_std | {all:.4} |"),
        "{md}"
    );
    assert!(
        line_after(&md, "| CoordiGraph mean ± std", 2)
            .starts_with("| CoordiGraph explained_variance | "),
        "{md}"
    );

    let last = (last_rows_mean(&runs[0], "mean_log_std", 5)
        + last_rows_mean(&runs[1], "mean_log_std", 5))
        / 2.0;
    assert!(
        (last - all).abs() > 1e-3,
        "the window must matter for this test"
    );
    let md = cli(&["--metric", "mean_log_std", "--last", "5"]);
    assert!(
        md.contains(&format!(
            "| CoordiGraph mean_log_std (last 5) | {last:.4} |"
        )),
        "{md}"
    );
    let json: serde_json::Value = serde_json::from_str(&cli(&[
        "--metric",
        "mean_log_std",
        "--last",
        "5",
        "--format",
        "json",
    ]))
    .unwrap();
    let got = json["coordigraph"]["hopper"]["metrics"]["mean_log_std"]
        .as_f64()
        .unwrap();
    assert!((got - last).abs() < 1e-12, "{json}");

    // A column no run has is named, with the columns there are; --last needs a --metric.
    let error = stderr_of_failure(&table_cli(
        &[&args[..], &["--metric", "mean_log_sd"]].concat(),
    ));
    assert!(
        error.contains("--metric mean_log_sd: none of the 2 runs' metrics.csv has this column")
            && error.contains("mean_log_std"),
        "{error}"
    );
    let error = stderr_of_failure(&table_cli(&[&args[..], &["--last", "5"]].concat()));
    assert!(error.contains("--metric"), "{error}");
}

#[test]
fn diagnostics_rows_average_each_runs_training_kl_and_clip_fraction() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("results/evidence");
    let runs: Vec<std::path::PathBuf> = [
        "hopper-coordigraph-s0",
        "hopper-coordigraph-s1",
        "hopper-nervenet-s0",
    ]
    .iter()
    .map(|name| root.join(name))
    .collect();
    let args: Vec<&str> = runs.iter().map(|r| r.to_str().unwrap()).collect();
    let md = stdout_of(&table_cli(&[&args[..], &["--diagnostics"]].concat()));
    let kl = (column_mean(&runs[0], "approx_kl") + column_mean(&runs[1], "approx_kl")) / 2.0;
    let clip =
        (column_mean(&runs[0], "clip_fraction") + column_mean(&runs[1], "clip_fraction")) / 2.0;
    assert!(
        md.contains(&format!("| CoordiGraph mean KL | {kl:.4} |")),
        "{md}"
    );
    assert!(
        md.contains(&format!("| CoordiGraph clip fraction | {clip:.3} |")),
        "{md}"
    );
    let one = column_mean(&runs[2], "approx_kl");
    assert!(
        md.contains(&format!("| Traditional graph mean KL | {one:.4} |")),
        "{md}"
    );
    assert!(
        line_after(&md, "| CoordiGraph mean ± std", 1).starts_with("| CoordiGraph mean KL"),
        "{md}"
    );

    let json: serde_json::Value = serde_json::from_str(&stdout_of(&table_cli(
        &[&args[..], &["--diagnostics", "--format", "json"]].concat(),
    )))
    .unwrap();
    let cell = &json["coordigraph"]["hopper"];
    assert!(
        (cell["approx_kl"].as_f64().unwrap() - kl).abs() < 1e-12,
        "{json}"
    );
    assert!(
        (cell["clip_fraction"].as_f64().unwrap() - clip).abs() < 1e-12,
        "{json}"
    );
    let plain: serde_json::Value = serde_json::from_str(&stdout_of(&table_cli(
        &[&args[..], &["--format", "json"]].concat(),
    )))
    .unwrap();
    assert!(
        plain["coordigraph"]["hopper"].get("approx_kl").is_none(),
        "only when asked"
    );

    // A record without its metrics.csv cannot give diagnostics, and says which file is missing.
    let tmp = tempfile::tempdir().unwrap();
    let bare = policy_run_dir(tmp.path(), "hopper", "mlp", 0, 1.0);
    let error = stderr_of_failure(&table_cli(&[bare.to_str().unwrap(), "--diagnostics"]));
    assert!(
        error.contains("--diagnostics: cannot read") && error.contains("metrics.csv"),
        "{error}"
    );
}
