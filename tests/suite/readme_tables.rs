//! The results tables in README and the docs printed from committed run records: every `coordigraph table
//! results/…` (or `scripts/experiments/generalisation.sh --table results/…`) command in a code block of a file in
//! [`FILES`] is run, and the table it prints (all its output before a blank line) must be the Markdown table that
//! follows the block, byte for byte; where a ```json block follows instead, the JSON it prints must be that
//! block's value (the block may lay it out differently). A `table --stats` command prints Table 2 and then the
//! statistics' tables; the table that follows it may be any one of them, whole. So a table cannot drift from the
//! records it names (an edited cell, a record added or removed). A command may go on over lines ending in `\`.

use crate::sweep_common;

use sweep_common::{documents, repo, shell};

/// The files whose tables are checked (relative to the repository root); the files that hold checked commands
/// must all be listed, so the test also fails if one of them has none.
const FILES: [&str; 3] = ["README.md", "docs/results.md", "docs/statistics.md"];

/// The commands whose tables the files show from records: they print a table first, and read only `results/`.
const CHECKED: [&str; 2] = [
    "coordigraph table results/",
    "scripts/experiments/generalisation.sh --table results/",
];

/// A checked command and the output its file shows after it.
struct Claim {
    line: usize,
    command: String,
    shown: Shown,
}

/// What a file shows as a command's output.
#[derive(Debug, PartialEq)]
enum Shown {
    /// A Markdown table, compared byte for byte.
    Table(String),
    /// A ```json block, compared as a JSON value.
    Json(String),
}

/// Pairs each code block's checked command with the first Markdown table after the block.
fn claims(file: &str, readme: &str) -> Vec<Claim> {
    let lines: Vec<&str> = readme.lines().collect();
    let mut claims = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        if !lines[i].starts_with("```") {
            i += 1;
            continue;
        }
        let mut end = i + 1;
        while end < lines.len() && !lines[end].starts_with("```") {
            end += 1;
        }
        let commands: Vec<(usize, String)> = (i + 1..end)
            .filter(|&n| CHECKED.iter().any(|prefix| lines[n].starts_with(prefix)))
            .map(|n| (n, joined(&lines[n..end])))
            .collect();
        assert!(
            commands.len() <= 1,
            "{file}:{}: one checked command ({CHECKED:?}) per code block, so the table after it is its output",
            i + 1
        );
        if let Some((n, command)) = commands.into_iter().next() {
            let start = (end + 1..lines.len())
                .find(|&k| lines[k].starts_with('|') || lines[k].starts_with("```"))
                .unwrap_or_else(|| panic!("{file}:{}: no table after `{command}`", n + 1));
            let shown = if lines[start].starts_with('|') {
                let table: Vec<&str> = lines[start..]
                    .iter()
                    .take_while(|l| l.starts_with('|'))
                    .copied()
                    .collect();
                Shown::Table(table.join("\n") + "\n")
            } else if lines[start] == "```json" {
                let block: Vec<&str> = lines[start + 1..]
                    .iter()
                    .take_while(|l| !l.starts_with("```"))
                    .copied()
                    .collect();
                Shown::Json(block.join("\n"))
            } else {
                panic!(
                    "{file}:{}: no table or ```json block after `{command}`",
                    n + 1
                )
            };
            claims.push(Claim {
                line: n + 1,
                command: command.split(" #").next().unwrap().trim().to_string(),
                shown,
            });
        }
        i = end + 1;
    }
    claims
}

#[test]
fn tables_are_what_their_commands_print_from_the_records() {
    for file in FILES {
        let text = std::fs::read_to_string(repo(file)).unwrap();
        let claims = claims(file, &text);
        assert!(
            !claims.is_empty(),
            "{file} names no checked command ({CHECKED:?})"
        );
        for claim in claims {
            check(file, &claim);
        }
    }
}

/// A command from its first line on, continued over lines that end in `\\`.
fn joined(lines: &[&str]) -> String {
    let mut command = String::new();
    for line in lines {
        let line = line.trim();
        match line.strip_suffix('\\') {
            Some(head) => {
                command.push_str(head.trim_end());
                command.push(' ');
            }
            None => {
                command.push_str(line);
                break;
            }
        }
    }
    command
}

/// Runs a claim's command from the repository root and compares the table it prints with the file's.
fn check(file: &str, claim: &Claim) {
    let output = shell(&claim.command);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{file}:{}: `{}` failed:\n{}",
        claim.line,
        claim.command,
        String::from_utf8_lossy(&output.stderr)
    );
    match &claim.shown {
        Shown::Table(table) if claim.command.contains("--stats") => {
            // With --stats `table` prints Table 2 and then the statistics' sections, each with its own table: a
            // file may show any one of them, whole.
            let printed = markdown_tables(&stdout);
            assert!(
                printed.contains(table),
                "{file}:{}: the table after `{}` is none of the {} tables it prints:\n{}",
                claim.line,
                claim.command,
                printed.len(),
                printed.join("\n")
            );
        }
        Shown::Table(table) => {
            // The first paragraph it prints: all of `table`'s output; the study script's table, before its
            // footnote.
            let printed = match stdout.split_once("\n\n") {
                Some((first, _)) => format!("{first}\n"),
                None => stdout.to_string(),
            };
            assert_eq!(
                &printed, table,
                "{file}:{}: the table after `{}` is not what it prints",
                claim.line, claim.command
            );
        }
        Shown::Json(block) => {
            let printed: serde_json::Value = serde_json::from_str(&stdout).unwrap_or_else(|e| {
                panic!(
                    "{file}:{}: `{}` printed no JSON: {e}",
                    claim.line, claim.command
                )
            });
            let shown: serde_json::Value = serde_json::from_str(block).unwrap_or_else(|e| {
                panic!("{file}:{}: the ```json block is not JSON: {e}", claim.line)
            });
            assert_eq!(
                printed, shown,
                "{file}:{}: the JSON after `{}` is not what it prints",
                claim.line, claim.command
            );
        }
    }
}

/// The Markdown tables in a command's output: each run of lines that start with `|`, with its closing newline.
fn markdown_tables(output: &str) -> Vec<String> {
    let mut tables = Vec::new();
    let mut current = String::new();
    for line in output.lines() {
        if line.starts_with('|') {
            current.push_str(line);
            current.push('\n');
        } else if !current.is_empty() {
            tables.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        tables.push(current);
    }
    tables
}

/// No file outside [`FILES`] holds a checked command (it would go unchecked): README and every doc are scanned.
#[test]
fn every_file_with_checked_commands_is_checked() {
    for file in documents() {
        let text = std::fs::read_to_string(repo(&file)).unwrap();
        assert!(
            claims(&file, &text).is_empty() || FILES.contains(&file.as_str()),
            "{file} shows tables from checked commands ({CHECKED:?}) but is not in FILES"
        );
    }
}

#[test]
fn a_claim_is_the_first_table_after_its_block() {
    let readme = "text\n```sh\ncoordigraph table results/x/*/ --paper   # below\nother\n```\n\nprose\n\n| a |\n|---|\n| 1 |\n\n| b |\n";
    let found = claims("x.md", readme);
    assert_eq!(found.len(), 1);
    assert_eq!(found[0].command, "coordigraph table results/x/*/ --paper");
    assert_eq!(found[0].shown, Shown::Table("| a |\n|---|\n| 1 |\n".into()));
    assert_eq!(found[0].line, 3);
    // Commands over `runs/` (not committed) are recipes, not checked claims.
    assert!(claims("x.md", "```sh\ncoordigraph table runs/x/*/\n```\n| a |\n").is_empty());
    let study =
        "```sh\nscripts/experiments/generalisation.sh --table results/e results/g\n```\n| a |\n";
    assert_eq!(
        claims("x.md", study)[0].shown,
        Shown::Table("| a |\n".into())
    );
    // A command over continued lines, shown as JSON.
    let json = "```sh\ncoordigraph table results/a \\\n    results/b --format json\n```\n\n```json\n{\"a\": 1}\n```\n";
    let found = claims("x.md", json);
    assert_eq!(
        found[0].command,
        "coordigraph table results/a results/b --format json"
    );
    assert_eq!(found[0].shown, Shown::Json("{\"a\": 1}".into()));
}

#[test]
fn markdown_tables_are_the_runs_of_table_lines() {
    let output = "| a |\n|---|\n| 1 |\n\n### Section\n\ntext\n\n| b | c |\n|---|---|\n| 2 | 3 |\n";
    assert_eq!(
        markdown_tables(output),
        ["| a |\n|---|\n| 1 |\n", "| b | c |\n|---|---|\n| 2 | 3 |\n"]
    );
    assert!(markdown_tables("no table here\n").is_empty());
}
