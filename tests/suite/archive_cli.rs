//! `coordigraph archive`: finished runs' records, without checkpoints, read by `table` and `plot` as the runs are.

use crate::sweep_common;

use serde_json::json;
use sweep_common::*;

#[test]
fn records_print_the_same_table_as_their_runs_and_are_not_overwritten() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tiny_sweep(tmp.path(), 2, json!({}));
    let sweep = tmp.path().join("sweep");
    let sweep_arg = sweep.to_str().unwrap();
    ok(&coordigraph(&[
        "sweep",
        "--config",
        file.to_str().unwrap(),
        "--out",
        sweep_arg,
    ]));

    let records = tmp.path().join("results");
    let records_arg = records.to_str().unwrap();
    let stdout = ok(&coordigraph(&["archive", sweep_arg, "--into", records_arg]));
    assert!(
        stdout.contains("2 record(s) written, 0 already in"),
        "{stdout}"
    );
    let mut record_dirs: Vec<String> = std::fs::read_dir(&records)
        .unwrap()
        .map(|e| e.unwrap().path().to_str().unwrap().to_string())
        .collect();
    record_dirs.sort();
    assert_eq!(record_dirs.len(), 2, "{record_dirs:?}");
    for dir in &record_dirs {
        let path = std::path::Path::new(dir);
        assert!(path.join("summary.json").is_file(), "{dir}");
        assert!(
            !path.join("checkpoints").exists(),
            "checkpoints stay out of {dir}"
        );
        assert!(!path.join("metrics.mcap").exists(), "{dir}");
    }

    let from_runs = ok(&coordigraph(&["table", sweep_arg, "--format", "json"]));
    let mut table_args = vec!["table"];
    table_args.extend(record_dirs.iter().map(String::as_str));
    table_args.extend(["--format", "json"]);
    assert_eq!(ok(&coordigraph(&table_args)), from_runs);

    let png = tmp.path().join("curves.png");
    let mut plot_args = vec!["plot"];
    plot_args.extend(record_dirs.iter().map(String::as_str));
    plot_args.extend(["--out", png.to_str().unwrap()]);
    let plotted = ok(&coordigraph(&plot_args));
    assert!(plotted.contains("1 curve(s) from 2 run(s)"), "{plotted}");

    let again = ok(&coordigraph(&["archive", sweep_arg, "--into", records_arg]));
    assert!(
        again.contains("0 record(s) written, 2 already in"),
        "{again}"
    );

    // A record under the same name from a different run is refused, naming the file that differs.
    let summary = std::path::Path::new(&record_dirs[0]).join("summary.json");
    let original = read(&summary);
    std::fs::write(&summary, original.replace("\"seed\"", "\"seed\" ")).unwrap();
    let error = fails(&coordigraph(&["archive", sweep_arg, "--into", records_arg]));
    assert!(
        error.contains("summary.json differs from")
            && error.contains("a different run was archived"),
        "{error}"
    );
}

#[test]
fn an_unfinished_run_is_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("not-a-run");
    std::fs::create_dir_all(&run).unwrap();
    let records = tmp.path().join("results");
    let archive = |extra: &[&str]| {
        let mut args = vec![
            "archive",
            run.to_str().unwrap(),
            "--into",
            records.to_str().unwrap(),
        ];
        args.extend(extra);
        coordigraph(&args)
    };
    let error = fails(&archive(&[]));
    assert!(
        error.contains("1 of the runs are not finished (no summary.json)")
            && error.contains("not-a-run")
            && error.contains("nothing was archived"),
        "{error}"
    );
    assert!(!records.exists());

    let skipped = archive(&["--skip-unfinished"]);
    assert!(ok(&skipped).contains("0 record(s) written"));
    let note = String::from_utf8_lossy(&skipped.stderr);
    assert!(note.contains("left out 1 unfinished run(s)"), "{note}");

    // A summary without the rest of the run is not a record either: the missing file is named.
    std::fs::write(run.join("summary.json"), "{}").unwrap();
    let error = fails(&archive(&[]));
    assert!(
        error.contains("not-a-run is not a finished run")
            && error.contains("config.json is missing"),
        "{error}"
    );
}
