//! One graph policy across agents from the command line: a CentipedeFour run evaluated zero-shot on
//! CentipedeSix and CentipedeTen (`eval --env`), and fine-tuned there (`run.init_from`), with clear errors
//! for a policy that does not fit.

use crate::common;

use std::path::Path;

use common::{cli_fails, cli_ok, train_args, train_config, TINY_TRAINING};

fn train(config: &str, out: &Path, extra: &[&str]) {
    train_config(config, out, &TINY_TRAINING, extra);
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn a_centipede_four_policy_evaluates_and_fine_tunes_on_longer_centipedes() {
    let tmp = tempfile::tempdir().unwrap();
    for kind in ["coordigraph", "nervenet"] {
        let source = tmp.path().join(format!("{kind}-four"));
        train(&format!("configs/{kind}/centipede_four.json"), &source, &[]);
        for env in ["centipede_six", "centipede_ten"] {
            let eval = cli_ok(&[
                "eval",
                "--run",
                source.to_str().unwrap(),
                "--episodes",
                "1",
                "--deterministic",
                "--env",
                env,
            ]);
            assert!(
                eval.stdout.contains(&format!("on {env}: return")),
                "{}",
                eval.stdout
            );
        }

        // Fine-tuning starts from the source policy: its first iteration differs from a fresh run's.
        let config = format!("configs/{kind}/centipede_six.json");
        let fresh = tmp.path().join(format!("{kind}-six-fresh"));
        let tuned = tmp.path().join(format!("{kind}-six-tuned"));
        train(&config, &fresh, &[]);
        let init = format!("run.init_from={}", source.display());
        train(&config, &tuned, &["--set", &init]);
        assert!(read(&tuned.join("config.json")).contains("init_from"));
        assert_ne!(
            read(&fresh.join("metrics.csv")),
            read(&tuned.join("metrics.csv")),
            "{kind}: run.init_from had no effect"
        );
    }
}

#[test]
fn policies_that_do_not_fit_are_refused_with_the_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let mlp = tmp.path().join("mlp-hopper");
    train("configs/mlp/hopper.json", &mlp, &[]);

    // The MLP reads the flat observation, which differs between agents.
    let eval = cli_fails(&["eval", "--run", mlp.to_str().unwrap(), "--env", "walker2d"]);
    assert!(eval.stderr.contains("on walker2d"), "{}", eval.stderr);

    let out = tmp.path().join("refused");
    let missing = tmp.path().join("no-such-run");
    for (source, expect) in [
        (missing.as_path(), "run.init_from"),
        (mlp.as_path(), "does not fit"),
    ] {
        let init = format!("run.init_from={}", source.display());
        let args = train_args(
            "configs/coordigraph/centipede_six.json",
            &out,
            &TINY_TRAINING,
            &["--set", &init],
        );
        let run = cli_fails(&args);
        assert!(run.stderr.contains(expect), "{}", run.stderr);
        // A source that does not exist is a config error: no run directory is made.
        if expect == "run.init_from" {
            assert!(!out.exists());
        }
        let _ = std::fs::remove_dir_all(&out);
    }
}
