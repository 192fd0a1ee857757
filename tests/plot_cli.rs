//! `coordigraph plot`: learning curves of real (tiny) runs as PNG and SVG.

mod sweep_common;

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
}
