//! README's results tables printed from committed run records: every `coordigraph table results/…` (or
//! `scripts/experiments/generalisation.sh --table results/…`) command in a README code block is run, and the table
//! it prints (all its output before a blank line) must be the Markdown table that follows the block, byte for
//! byte. So a table in README cannot drift from the records it names (an edited cell, a record added or removed).

mod sweep_common;

use std::process::Command;

use sweep_common::{repo, BIN};

/// The commands whose tables README shows from records: they print a table first, and read only `results/`.
const CHECKED: [&str; 2] = [
    "coordigraph table results/",
    "scripts/experiments/generalisation.sh --table results/",
];

/// A checked command and the table README shows after it.
struct Claim {
    line: usize,
    command: String,
    table: String,
}

/// Pairs each code block's checked command with the first Markdown table after the block.
fn claims(readme: &str) -> Vec<Claim> {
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
        let commands: Vec<(usize, &str)> = (i + 1..end)
            .map(|n| (n, lines[n]))
            .filter(|(_, l)| CHECKED.iter().any(|prefix| l.starts_with(prefix)))
            .collect();
        assert!(
            commands.len() <= 1,
            "README.md:{}: one checked command ({CHECKED:?}) per code block, so the table after it is its output",
            i + 1
        );
        if let Some(&(n, command)) = commands.first() {
            let start = (end + 1..lines.len())
                .find(|&k| lines[k].starts_with('|') || lines[k].starts_with("```"))
                .filter(|&k| lines[k].starts_with('|'))
                .unwrap_or_else(|| panic!("README.md:{}: no table after `{command}`", n + 1));
            let table: Vec<&str> = lines[start..]
                .iter()
                .take_while(|l| l.starts_with('|'))
                .copied()
                .collect();
            claims.push(Claim {
                line: n + 1,
                command: command.split(" #").next().unwrap().trim().to_string(),
                table: table.join("\n") + "\n",
            });
        }
        i = end + 1;
    }
    claims
}

#[test]
fn readme_tables_are_what_their_commands_print_from_the_records() {
    let readme = std::fs::read_to_string(repo("README.md")).unwrap();
    let claims = claims(&readme);
    assert!(
        !claims.is_empty(),
        "README names no checked command ({CHECKED:?})"
    );
    for claim in claims {
        // The shell expands the command's globs and braces, as it does for a reader pasting it.
        let script = match claim.command.strip_prefix("coordigraph ") {
            Some(args) => format!("\"$COORDIGRAPH_BIN\" {args}"),
            None => claim.command.clone(),
        };
        let output = Command::new("bash")
            .arg("-c")
            .arg(&script)
            .env("COORDIGRAPH_BIN", BIN)
            .current_dir(repo(""))
            .output()
            .expect("run bash");
        let stdout = String::from_utf8_lossy(&output.stdout);
        // The first paragraph it prints: all of `table`'s output; the study script's table, before its footnote.
        let printed = match stdout.split_once("\n\n") {
            Some((first, _)) => format!("{first}\n"),
            None => stdout.to_string(),
        };
        assert!(
            output.status.success(),
            "README.md:{}: `{}` failed:\n{}",
            claim.line,
            claim.command,
            String::from_utf8_lossy(&output.stderr)
        );
        assert_eq!(
            printed, claim.table,
            "README.md:{}: the table after `{}` is not what it prints",
            claim.line, claim.command
        );
    }
}

#[test]
fn a_claim_is_the_first_table_after_its_block() {
    let readme = "text\n```sh\ncoordigraph table results/x/*/ --paper   # below\nother\n```\n\nprose\n\n| a |\n|---|\n| 1 |\n\n| b |\n";
    let found = claims(readme);
    assert_eq!(found.len(), 1);
    assert_eq!(found[0].command, "coordigraph table results/x/*/ --paper");
    assert_eq!(found[0].table, "| a |\n|---|\n| 1 |\n");
    assert_eq!(found[0].line, 3);
    // Commands over `runs/` (not committed) are recipes, not checked claims.
    assert!(claims("```sh\ncoordigraph table runs/x/*/\n```\n| a |\n").is_empty());
    let study =
        "```sh\nscripts/experiments/generalisation.sh --table results/e results/g\n```\n| a |\n";
    assert_eq!(claims(study)[0].table, "| a |\n");
}
