//! Every relative link in README.md and docs/*.md points at a file of the repository, and a `#fragment` into a
//! Markdown file names one of its headings (as GitHub derives anchors from them). Links outside the repository
//! (`http:`, `https:`, `mailto:`) are not followed.

use crate::sweep_common::{documents, repo};

use std::path::Path;

/// The lines of `text` outside fenced code blocks, with their line numbers (from 1).
fn prose(text: &str) -> Vec<(usize, &str)> {
    let mut fenced = false;
    let mut lines = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
        } else if !fenced {
            lines.push((n + 1, line));
        }
    }
    lines
}

/// The targets of the inline links `[text](target)` and images `![alt](target)` on each prose line.
fn links(text: &str) -> Vec<(usize, String)> {
    let mut found = Vec::new();
    for (n, line) in prose(text) {
        let mut rest = line;
        while let Some(at) = rest.find("](") {
            let after = &rest[at + 2..];
            let Some(end) = after.find(')') else { break };
            // A title after the address (`[a](b "title")`) is not part of it.
            let target = after[..end].split_whitespace().next().unwrap_or("");
            found.push((n, target.to_string()));
            rest = &after[end..];
        }
    }
    found
}

/// GitHub's anchor of a heading: lower case, spaces to hyphens, punctuation other than `-` and `_` dropped.
fn anchor(heading: &str) -> String {
    heading
        .trim()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => {
                Some(c.to_lowercase().next().unwrap())
            }
            _ => None,
        })
        .collect()
}

/// The anchors of a Markdown text's headings.
fn anchors(text: &str) -> Vec<String> {
    prose(text)
        .into_iter()
        .filter(|(_, l)| l.starts_with('#'))
        .map(|(_, l)| anchor(l.trim_start_matches('#')))
        .collect()
}

/// What is wrong with each relative link of `file` (relative to `root`), one message per broken link.
fn broken(root: &Path, file: &str) -> Vec<String> {
    let path = root.join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    let dir = path.parent().unwrap();
    let mut problems = Vec::new();
    for (line, target) in links(&text) {
        if target.is_empty()
            || ["http://", "https://", "mailto:"]
                .iter()
                .any(|p| target.starts_with(p))
        {
            continue;
        }
        let (address, fragment) = match target.split_once('#') {
            Some((a, f)) => (a, Some(f)),
            None => (target.as_str(), None),
        };
        let linked = if address.is_empty() {
            path.clone()
        } else {
            dir.join(address)
        };
        if !linked.exists() {
            problems.push(format!("{file}:{line}: `{target}`: no such file"));
            continue;
        }
        if let Some(fragment) = fragment {
            if linked.extension().is_some_and(|e| e == "md") {
                let text = std::fs::read_to_string(&linked).unwrap();
                if !anchors(&text).iter().any(|a| a == fragment) {
                    problems.push(format!("{file}:{line}: `{target}`: no such heading"));
                }
            }
        }
    }
    problems
}

#[test]
fn every_relative_link_in_readme_and_docs_resolves() {
    let files = documents();
    assert!(files.len() > 1, "no docs/*.md found");
    let problems: Vec<String> = files.iter().flat_map(|f| broken(&repo(""), f)).collect();
    assert!(
        problems.is_empty(),
        "broken links:\n{}",
        problems.join("\n")
    );
}

#[test]
fn a_broken_link_is_found() {
    let root = std::env::temp_dir().join(format!("docs-links-{}", std::process::id()));
    std::fs::create_dir_all(root.join("docs")).unwrap();
    std::fs::write(root.join("docs/a.md"), "# A title\n\n## Run records\n").unwrap();
    let readme =
        "see [a](docs/a.md), [b](docs/b.md), [c](docs/a.md#run-records), [d](docs/a.md#nope)\n\
                  ![e](docs/e.png) [f](https://example.org/x) [g](#a-heading)\n\
                  ```\n[h](not/checked.md)\n```\n## A heading\n";
    std::fs::write(root.join("README.md"), readme).unwrap();
    let problems = broken(&root, "README.md");
    std::fs::remove_dir_all(&root).unwrap();
    assert_eq!(
        problems,
        [
            "README.md:1: `docs/b.md`: no such file",
            "README.md:1: `docs/a.md#nope`: no such heading",
            "README.md:2: `docs/e.png`: no such file",
        ]
    );
    assert_eq!(
        anchor(" Table 2 and the paper's studies: how they are run"),
        "table-2-and-the-papers-studies-how-they-are-run"
    );
}
