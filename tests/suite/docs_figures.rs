//! The docs' figures are what their commands draw from the committed records: every `coordigraph plot results/...
//! --out docs/NAME` line in a code block of README.md or docs/*.md is run with its `--out` redirected to a
//! temporary file, which must equal the committed `docs/NAME` byte for byte (the figures are deterministic:
//! the same records, font and bootstrap seed give the same pixels), as readme_tables does for the tables.

use crate::sweep_common;

use sweep_common::{documents, repo, shell};

/// The checked commands of `file`: (line number, command, the figure it names under docs/).
fn figure_commands(file: &str, text: &str) -> Vec<(usize, String, String)> {
    let mut inside = false;
    let mut found = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.starts_with("```") {
            inside = !inside;
            continue;
        }
        let line = line.trim();
        if !inside || !line.starts_with("coordigraph plot results/") {
            continue;
        }
        let command = line.split(" #").next().unwrap().trim().to_string();
        let figure = command
            .split_whitespace()
            .skip_while(|word| *word != "--out")
            .nth(1)
            .unwrap_or_else(|| panic!("{file}:{}: `{command}` has no --out", n + 1));
        if !figure.starts_with("docs/") {
            continue; // an example of the command, not a figure the docs show
        }
        found.push((n + 1, command.clone(), figure.to_string()));
    }
    found
}

#[test]
fn figures_are_what_their_commands_draw_from_the_records() {
    let tmp = tempfile::tempdir().unwrap();
    let mut checked = 0;
    for file in &documents() {
        let text = std::fs::read_to_string(repo(file)).unwrap();
        for (line, command, figure) in figure_commands(file, &text) {
            let drawn = tmp.path().join(format!("{checked}.png"));
            let redirected = command.replace(
                &format!("--out {figure}"),
                &format!("--out {}", drawn.display()),
            );
            let output = shell(&redirected);
            assert!(
                output.status.success(),
                "{file}:{line}: `{command}` failed:\n{}",
                String::from_utf8_lossy(&output.stderr)
            );
            let committed = std::fs::read(repo(&figure))
                .unwrap_or_else(|e| panic!("{file}:{line}: {figure} is not committed: {e}"));
            assert!(
                std::fs::read(&drawn).unwrap() == committed,
                "{file}:{line}: {figure} is not what `{command}` draws from the records now: run it again"
            );
            checked += 1;
        }
    }
    assert!(
        checked >= 5,
        "only {checked} documented figures found: is the prefix right?"
    );
}
