//! `coordigraph table`: the paper's Table 2 shape from run summaries.

use std::process::Command;

use coordigraph::experiment::table::{render, TableFormat};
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

#[test]
fn rows_per_seed_and_a_mean_row_per_model_columns_in_paper_order() {
    let runs = [
        summary("walker2d", "mlp", 1, 300.0),
        summary("hopper", "mlp", 0, 100.0),
        summary("hopper", "mlp", 1, 200.0),
        summary("centipede_four", "mlp", 0, 50.0),
    ];
    let md = render(&runs, TableFormat::Md);
    let lines: Vec<&str> = md.lines().collect();
    assert_eq!(
        lines[0], "| model | hopper | walker2d | centipede_four |",
        "{md}"
    );
    assert_eq!(
        lines[2], "| mlp run 1 | 100.0 (s0) | 300.0 (s1) | 50.0 (s0) |",
        "{md}"
    );
    assert_eq!(lines[3], "| mlp run 2 | 200.0 (s1) |  |  |", "{md}");
    assert_eq!(
        lines[4], "| mlp mean ± std | 150.0 ± 50.0 | 300.0 ± 0.0 | 50.0 ± 0.0 |",
        "{md}"
    );
    let csv = render(&runs, TableFormat::Csv);
    assert!(
        csv.starts_with("model,hopper,walker2d,centipede_four\n"),
        "{csv}"
    );
    let json: serde_json::Value = serde_json::from_str(&render(&runs, TableFormat::Json)).unwrap();
    assert_eq!(json["mlp"]["hopper"]["mean"], 150.0);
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
