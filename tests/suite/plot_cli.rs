//! `coordigraph plot`: learning curves of real (tiny) runs as PNG and SVG.

use crate::sweep_common;

use serde_json::json;
use sweep_common::*;

#[test]
fn curves_of_a_sweep_are_drawn_as_png_and_svg() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tiny_sweep(tmp.path(), 4, json!({"grid": {"ppo.lr": [0.0003, 0.001]}}));
    let out = tmp.path().join("sweep");
    ok(&coordigraph(&[
        "sweep",
        "--config",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));

    let png = tmp.path().join("curves.png");
    let merged = coordigraph(&[
        "plot",
        out.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    let error = fails(&merged);
    assert!(
        error.contains("two mlp runs on hopper with seed 0") && error.contains("--variant"),
        "two settings' runs are not averaged into one curve: {error}"
    );
    let stdout = ok(&coordigraph(&[
        "plot",
        out.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
        "--variant",
        "ppo.lr",
    ]));
    assert!(
        stdout.contains("1 panel(s), 2 curve(s) from 4 run(s)"),
        "{stdout}"
    );
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG");
    assert!(
        bytes.len() > 5_000,
        "a 520×380 plot with text is more than {} bytes",
        bytes.len()
    );

    let svg = tmp.path().join("curves.svg");
    ok(&coordigraph(&[
        "plot",
        out.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
        "--band",
        "std",
        "--variant",
        "ppo.lr",
    ]));
    let text = read(&svg);
    assert!(text.starts_with("<svg"), "{}", &text[..100.min(text.len())]);
    for label in [
        "hopper (mean, ± std over seeds)",
        "MLP (lr=0.0003) (2 seeds)",
        "MLP (lr=0.001) (2 seeds)",
        "environment steps",
        "evaluation return",
    ] {
        assert!(text.contains(label), "{label:?} missing from the SVG");
    }

    let bad = coordigraph(&[
        "plot",
        out.to_str().unwrap(),
        "--out",
        tmp.path().join("c.pdf").to_str().unwrap(),
    ]);
    assert!(fails(&bad).contains("must end in .svg or .png"));

    // A training diagnostic, at every iteration, labelled by its column.
    let kl = tmp.path().join("kl.svg");
    let stdout = ok(&coordigraph(&[
        "plot",
        out.to_str().unwrap(),
        "--out",
        kl.to_str().unwrap(),
        "--variant",
        "ppo.lr",
        "--metric",
        "approx_kl",
    ]));
    assert!(
        stdout.contains("1 panel(s), 2 curve(s) from 4 run(s)"),
        "{stdout}"
    );
    let text = read(&kl);
    assert!(text.contains("approx_kl") && !text.contains("evaluation return"));
    let unknown = coordigraph(&[
        "plot",
        out.to_str().unwrap(),
        "--out",
        kl.to_str().unwrap(),
        "--metric",
        "aprox_kl",
    ]);
    let error = fails(&unknown);
    assert!(
        error.contains("--metric aprox_kl")
            && error.contains("has no such column")
            && error.contains("clip_fraction"),
        "the error names the columns there are: {error}"
    );
}

/// A finished run record with just its summary.json (all `plot --profile` reads).
fn record(root: &std::path::Path, env: &str, policy: &str, seed: u64, ret: f64) {
    let dir = root.join(format!("{env}-{policy}-{seed}"));
    std::fs::create_dir_all(&dir).unwrap();
    let summary = json!({
        "run_dir": dir, "env": env, "policy": policy, "seed": seed, "iterations": 1, "global_step": 2048,
        "final_return_mean": ret, "final_return_std": 0.0, "final_returns": [ret], "steps_per_second": 1.0,
    });
    std::fs::write(dir.join("summary.json"), summary.to_string()).unwrap();
}

#[test]
fn profile_figures_show_profiles_and_aggregate_iqm() {
    let tmp = tempfile::tempdir().unwrap();
    let records = tmp.path().join("records");
    for (seed, ret) in [1000.0, 2000.0, 3000.0, 4000.0, 10000.0].iter().enumerate() {
        record(&records, "hopper", "coordigraph", seed as u64, *ret);
    }
    for (seed, ret) in [500.0, 1500.0, 2500.0].iter().enumerate() {
        record(&records, "hopper", "nervenet", seed as u64, *ret);
    }
    record(&records, "walker2d", "coordigraph", 0, 3586.0);
    record(&records, "walker2d", "coordigraph", 1, 7172.0);
    record(&records, "walker2d", "nervenet", 0, 3586.0);
    let dir = records.to_str().unwrap();

    let svg = tmp.path().join("profile.svg");
    let output = coordigraph(&[
        "plot",
        dir,
        "--profile",
        "--out",
        svg.to_str().unwrap(),
        "--bootstrap",
        "500",
    ]);
    let stdout = ok(&output);
    assert!(
        stdout.contains("aggregate IQM of 2 model(s), 10 run(s) on 2 agent(s)")
            && stdout.contains("500 bootstrap resamples, seed 0"),
        "{stdout}"
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("note: Traditional graph on walker2d: 1 run, left out"),
        "{stderr}"
    );
    let text = read(&svg);
    assert!(text.starts_with("<svg"), "{}", &text[..100.min(text.len())]);
    // CoordiGraph's aggregate IQM: seven normalised runs, one cut from each end.
    let iqm = (9000.0 / 2671.0 + 1.0 + 2.0) / 5.0;
    for label in [
        "Performance profiles (95% bootstrap band)".to_string(),
        "Aggregate IQM (95% stratified bootstrap CI)".to_string(),
        "CoordiGraph (7 runs, 2 agents)".to_string(),
        "Traditional graph (3 runs, 1 agent)".to_string(),
        format!("CoordiGraph: {iqm:.3} ["),
        format!("Traditional graph: {:.3} [", 1500.0 / 2671.0),
        "fraction of runs with score &gt; τ".to_string(),
    ] {
        assert!(text.contains(&label), "{label:?} missing from the SVG");
    }
    let again = tmp.path().join("again.svg");
    ok(&coordigraph(&[
        "plot",
        dir,
        "--profile",
        "--out",
        again.to_str().unwrap(),
        "--bootstrap",
        "500",
    ]));
    assert_eq!(read(&again), text, "the same seed draws the same figure");

    let png = tmp.path().join("profile.png");
    ok(&coordigraph(&[
        "plot",
        dir,
        "--profile",
        "--out",
        png.to_str().unwrap(),
        "--bootstrap",
        "200",
        "--seed",
        "9",
    ]));
    assert!(std::fs::read(&png)
        .unwrap()
        .starts_with(b"\x89PNG\r\n\x1a\n"));

    let bad = coordigraph(&[
        "plot",
        dir,
        "--profile",
        "--out",
        png.to_str().unwrap(),
        "--bootstrap",
        "0",
    ]);
    assert!(fails(&bad).contains("--bootstrap: 0 bootstrap resamples"));
    let without = coordigraph(&["plot", dir, "--out", png.to_str().unwrap(), "--seed", "1"]);
    assert!(fails(&without).contains("--profile"));

    // Single runs everywhere: nothing to normalise and aggregate.
    let single = tmp.path().join("single");
    record(&single, "hopper", "coordigraph", 0, 1000.0);
    let error = fails(&coordigraph(&[
        "plot",
        single.to_str().unwrap(),
        "--profile",
        "--out",
        png.to_str().unwrap(),
    ]));
    assert!(
        error.contains("nothing to plot: no model has at least 2 runs"),
        "{error}"
    );
}

/// A record keeps the config it was trained with, which today's build may refuse to train: its curve is still
/// drawn (by its agent, model and seed), and a config without those gets an error naming the key.
#[test]
fn records_whose_config_is_refused_today_are_still_drawn() {
    let record = repo("results/evidence/hopper-coordigraph-s0");
    let config = coordigraph::run::config::TrainConfig::from_file(record.join("config.json"), &[]);
    let refused = format!(
        "{:#}",
        config.expect_err("this record's k = 8 is refused today")
    );
    assert!(refused.contains("matrix_embedding"), "{refused}");

    let tmp = tempfile::tempdir().unwrap();
    let svg = tmp.path().join("curves.svg");
    let stdout = ok(&coordigraph(&[
        "plot",
        record.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
    ]));
    assert!(
        stdout.contains("1 panel(s), 1 curve(s) from 1 run(s)"),
        "{stdout}"
    );
    assert!(read(&svg).contains("CoordiGraph (1 seed)"));

    let broken = tmp.path().join("broken");
    std::fs::create_dir_all(&broken).unwrap();
    for file in ["metrics.csv", "summary.json"] {
        std::fs::copy(record.join(file), broken.join(file)).unwrap();
    }
    let mut config: serde_json::Value =
        serde_json::from_str(&read(&record.join("config.json"))).unwrap();
    config["policy"].as_object_mut().unwrap().remove("kind");
    std::fs::write(broken.join("config.json"), config.to_string()).unwrap();
    let error = fails(&coordigraph(&[
        "plot",
        broken.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
    ]));
    assert!(error.contains("has no /policy/kind"), "{error}");
}
