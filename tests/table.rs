//! `coordigraph table`: the paper's Table 2 shape from run summaries.

use std::process::Command;

use coordigraph::experiment::table::{render, table_of, TableFormat, TableOptions};
use coordigraph::experiment::RunSummary;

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
