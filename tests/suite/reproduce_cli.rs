//! `coordigraph reproduce`: a record trained again from its own config gives the same metrics.csv; a changed value
//! is found at its iteration and column; bad input gets a clear error.

use crate::common;

use common::{cli_fails, cli_ok, train_config, TINY_TRAINING};

/// Four iterations of 16 steps on two environments, evaluated every two: `TINY_TRAINING` with these after it.
const FOUR_ITERATIONS: [&str; 6] = [
    "--set",
    "ppo.total_steps=128",
    "--set",
    "run.eval_every=2",
    "--set",
    "run.final_eval_episodes=2",
];

#[test]
fn a_record_reproduces_and_a_changed_value_is_found() {
    let tmp = tempfile::tempdir().unwrap();
    for (kind, env) in [("mlp", "hopper"), ("coordigraph", "centipede_four")] {
        let run = tmp.path().join(format!("{kind}-run"));
        train_config(
            &format!("configs/{kind}/{env}.json"),
            &run,
            &TINY_TRAINING,
            &[&FOUR_ITERATIONS[..], &["--set", "run.threads=1"]].concat(),
        );
        let records = tmp.path().join("records");
        cli_ok(&[
            "archive",
            run.to_str().unwrap(),
            "--into",
            records.to_str().unwrap(),
        ]);
        let record = records.join(format!("{kind}-run"));
        let record_arg = record.to_str().unwrap();
        let again = tmp.path().join(format!("{kind}-again"));
        let again_arg = again.to_str().unwrap();

        // On another thread count: training does not depend on it.
        let out = cli_ok(&[
            "reproduce",
            record_arg,
            "--out",
            again_arg,
            "--threads",
            "2",
        ]);
        assert!(
            out.stdout.contains(&format!(
                "{record_arg}: reproduced: metrics.csv identical over 4 iterations"
            )),
            "{kind}: {}",
            out.stdout
        );

        // A finished reproduction is compared as it is, without training again; one value changed in the record's
        // third row is named with its iteration, column and both values.
        let metrics = record.join("metrics.csv");
        let text = std::fs::read_to_string(&metrics).unwrap();
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let header: Vec<&str> = lines[0].split(',').collect();
        let column = header.iter().position(|c| *c == "value_loss").unwrap();
        let mut fields: Vec<String> = lines[3].split(',').map(str::to_string).collect();
        let logged = fields[column].clone();
        fields[column] = "12345.5".into();
        lines[3] = fields.join(",");
        std::fs::write(&metrics, lines.join("\n") + "\n").unwrap();
        let out = cli_fails(&["reproduce", record_arg, "--out", again_arg]);
        let expected = format!(
            "{record_arg}: not reproduced: metrics.csv identical over the first 2 iterations; at iteration 3 \
             `value_loss` is 12345.5 in the record and {} in the new run",
            logged.parse::<f64>().unwrap()
        );
        assert!(out.stderr.contains(&expected), "{kind}: {}", out.stderr);
        std::fs::write(&metrics, &text).unwrap();

        // A different run in --out is refused, not compared.
        let other = tmp.path().join(format!("{kind}-other"));
        train_config(
            &format!("configs/{kind}/{env}.json"),
            &other,
            &TINY_TRAINING,
            &[&FOUR_ITERATIONS[..], &["--set", "run.seed=9"]].concat(),
        );
        let out = cli_fails(&["reproduce", record_arg, "--out", other.to_str().unwrap()]);
        assert!(
            out.stderr.contains("holds another run") && out.stderr.contains("choose another --out"),
            "{}",
            out.stderr
        );
    }

    let out = cli_fails(&["reproduce", tmp.path().to_str().unwrap()]);
    assert!(
        out.stderr
            .contains("is not a run or record: config.json is missing"),
        "{}",
        out.stderr
    );
}
