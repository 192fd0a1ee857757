//! Runs a Python reference benchmark (scripts/bench/python/) as a subprocess and reads the JSON line it prints,
//! so `coordigraph bench` can time ours and the Python implementation in the same run.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use anyhow::{bail, Context};
use clap::Args;

/// The command that builds the venv the Python benchmarks run in.
pub const SETUP_COMMAND: &str = "scripts/bench/setup-python.sh";

/// Where the Python side of a comparison lives (both paths relative to the working directory unless absolute).
#[derive(Debug, Clone, Args)]
pub struct PythonArgs {
    /// Python interpreter of the benchmark venv (built by scripts/bench/setup-python.sh).
    #[arg(long, default_value = "target/bench-venv/bin/python")]
    pub python: PathBuf,
    /// Folder holding the Python benchmark scripts.
    #[arg(long, default_value = "scripts/bench/python")]
    pub python_scripts: PathBuf,
}

impl PythonArgs {
    /// The benchmark `script` (a file in `python_scripts`), once the venv's interpreter and the script are found.
    /// Called before anything is timed, so a missing venv is reported at once.
    pub fn script(&self, script: &str) -> anyhow::Result<PythonScript> {
        if !self.python.exists() {
            bail!(
                "the benchmark venv's Python {} does not exist: build the venv with `{SETUP_COMMAND}` (from the \
                 repository root), or pass --python",
                self.python.display()
            );
        }
        let path = self.python_scripts.join(script);
        if !path.is_file() {
            bail!(
                "benchmark script {} not found: run from the repository root, or pass --python-scripts",
                path.display()
            );
        }
        Ok(PythonScript {
            python: self.python.clone(),
            path,
        })
    }
}

/// A Python benchmark script and the interpreter that runs it.
#[derive(Debug, Clone)]
pub struct PythonScript {
    python: PathBuf,
    path: PathBuf,
}

impl PythonScript {
    /// Runs the script with `args`, feeding `stdin` if given, and parses the JSON object it prints as its last
    /// line of stdout.
    pub fn run_json(&self, args: &[String], stdin: Option<&str>) -> anyhow::Result<PythonResult> {
        let mut child = Command::new(&self.python)
            .arg(&self.path)
            .args(args)
            .stdin(if stdin.is_some() {
                Stdio::piped()
            } else {
                Stdio::null()
            })
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("cannot start {}", self.python.display()))?;
        if let Some(text) = stdin {
            let mut pipe = child
                .stdin
                .take()
                .context("the child's stdin is not piped")?;
            pipe.write_all(text.as_bytes())
                .with_context(|| format!("cannot write the input of {}", self.path.display()))?;
        }
        let output = child
            .wait_with_output()
            .with_context(|| format!("cannot wait for {}", self.path.display()))?;
        let stdout = String::from_utf8_lossy(&output.stdout);
        let stderr = String::from_utf8_lossy(&output.stderr);
        if !output.status.success() {
            bail!(
                "{} {} failed ({}):\n{}",
                self.python.display(),
                self.path.display(),
                output.status,
                last_lines(&stderr, 20)
            );
        }
        let line = stdout
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("");
        let json = serde_json::from_str(line).with_context(|| {
            format!(
                "{} printed no JSON result line (stdout: {:?}; stderr:\n{})",
                self.path.display(),
                last_lines(&stdout, 5),
                last_lines(&stderr, 20)
            )
        })?;
        Ok(PythonResult {
            script: self.path.clone(),
            json,
        })
    }
}

/// The JSON object a Python benchmark printed, with the script it came from (for error messages).
#[derive(Debug, Clone)]
pub struct PythonResult {
    pub script: PathBuf,
    pub json: serde_json::Value,
}

impl PythonResult {
    /// A number field of the result.
    pub fn number(&self, key: &str) -> anyhow::Result<f64> {
        self.json[key].as_f64().with_context(|| {
            format!(
                "{}: result has no number `{key}`: {}",
                self.script.display(),
                self.json
            )
        })
    }

    /// A field as display text (labels only: a missing field shows as `?`).
    pub fn label(&self, key: &str) -> String {
        match &self.json[key] {
            serde_json::Value::Null => "?".to_string(),
            serde_json::Value::String(text) => text.clone(),
            other => other.to_string(),
        }
    }
}

fn last_lines(text: &str, count: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(count)..].join("\n")
}
