//! The Slurm backend: a sweep's unfinished runs as one job array (one task per run), each task running
//! `coordigraph sweep run-one DIR --index I` into the same run directories as the local backend. Task resources
//! come from the plan: `--cpus-per-task` is the runs' `run.threads`, `--time` and `--mem` the sweep's
//! `slurm.time` and `slurm.mem`. Submitted jobs are recorded in `<sweep>/slurm/jobs.jsonl`; `sweep status`
//! asks `squeue` (and `sacct`, when accounting is on) about them.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};

use super::plan::{SweepDir, SweepPlan};
use crate::run::atomic_file::write_atomic;

const JOBS_JSONL: &str = "jobs.jsonl";

/// A submitted job array: array task t trains run `indices[t]`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobRecord {
    pub job_id: String,
    pub indices: Vec<usize>,
    pub script: PathBuf,
    pub submitted: String,
}

/// The job array script for runs `indices` of the plan; `exe` is the coordigraph binary the tasks run and
/// `workdir` their working directory. Paths should be absolute (tasks may start elsewhere).
pub fn render_script(
    sweep: &SweepDir,
    plan: &SweepPlan,
    indices: &[usize],
    exe: &Path,
    workdir: &Path,
) -> anyhow::Result<String> {
    if indices.is_empty() {
        bail!("no runs to submit");
    }
    if let Some(run) = plan.runs.iter().find(|r| r.threads_unset) {
        bail!(
            "run {} has run.threads 0 (every core), which Slurm cannot size a task for; set run.threads (e.g. \
             \"set\": {{\"run.threads\": 2}} in the sweep file)",
            run.name
        );
    }
    let slurm = &plan.slurm;
    let throttle = slurm
        .max_parallel
        .map_or(String::new(), |n| format!("%{n}"));
    let mut lines = vec![
        "#!/bin/bash".to_string(),
        format!("#SBATCH --job-name=sweep-{}", plan.name),
        format!("#SBATCH --array=0-{}{throttle}", indices.len() - 1),
        "#SBATCH --ntasks=1".to_string(),
        format!("#SBATCH --cpus-per-task={}", plan.max_threads()),
        format!("#SBATCH --time={}", slurm.time),
        format!("#SBATCH --mem={}", slurm.mem),
        format!("#SBATCH --output={}/%A_%a.out", sweep.slurm_dir().display()),
        format!("#SBATCH --chdir={}", workdir.display()),
    ];
    if let Some(partition) = &slurm.partition {
        lines.push(format!("#SBATCH --partition={partition}"));
    }
    let runs: Vec<String> = indices.iter().map(usize::to_string).collect();
    lines.extend([
        "set -euo pipefail".to_string(),
        format!(
            "# Sweep {} ({}): array task t trains run runs[t].",
            plan.name,
            sweep.path().display()
        ),
        format!("runs=({})", runs.join(" ")),
        format!(
            "exec {} sweep run-one {} --index \"${{runs[$SLURM_ARRAY_TASK_ID]}}\"",
            shell_quote(&exe.to_string_lossy()),
            shell_quote(&sweep.path().to_string_lossy())
        ),
    ]);
    Ok(lines.join("\n") + "\n")
}

/// Writes the script into `<sweep>/slurm/`, submits it with `sbatch` and records the job.
pub fn submit(
    sweep: &SweepDir,
    plan: &SweepPlan,
    indices: &[usize],
    exe: &Path,
    workdir: &Path,
) -> anyhow::Result<JobRecord> {
    let script = render_script(sweep, plan, indices, exe, workdir)?;
    let dir = sweep.slurm_dir();
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join(format!("job-{}.sh", read_jobs(sweep)?.len()));
    write_atomic(&path, script.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))?;
    let output = Command::new("sbatch")
        .arg("--parsable")
        .arg(&path)
        .output()
        .map_err(|error| match error.kind() {
            std::io::ErrorKind::NotFound => {
                anyhow::anyhow!(
                    "sbatch not found on PATH: --backend slurm needs a Slurm submit host"
                )
            }
            _ => anyhow::Error::new(error).context("cannot run sbatch"),
        })?;
    if !output.status.success() {
        bail!(
            "sbatch {} failed ({}): {}",
            path.display(),
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    // `--parsable` prints `<job id>` or `<job id>;<cluster>`.
    let stdout = String::from_utf8_lossy(&output.stdout);
    let job_id = stdout.trim().split(';').next().unwrap_or("").to_string();
    if job_id.is_empty() || !job_id.chars().all(|c| c.is_ascii_digit()) {
        bail!("sbatch printed no job id: {stdout:?}");
    }
    let record = JobRecord {
        job_id,
        indices: indices.to_vec(),
        script: path,
        submitted: chrono::Local::now().to_rfc3339(),
    };
    let jobs = dir.join(JOBS_JSONL);
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&jobs)
        .with_context(|| format!("cannot open {}", jobs.display()))?;
    writeln!(
        file,
        "{}",
        serde_json::to_string(&record).expect("a record serialises")
    )
    .and_then(|()| file.sync_all())
    .with_context(|| format!("cannot write {}", jobs.display()))?;
    Ok(record)
}

/// The jobs submitted for this sweep, oldest first.
pub fn read_jobs(sweep: &SweepDir) -> anyhow::Result<Vec<JobRecord>> {
    let path = sweep.slurm_dir().join(JOBS_JSONL);
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(error) => return Err(error).with_context(|| format!("cannot read {}", path.display())),
    };
    text.lines()
        .filter(|line| !line.trim().is_empty())
        .enumerate()
        .map(|(i, line)| {
            serde_json::from_str(line)
                .with_context(|| format!("{} line {}: not a job record", path.display(), i + 1))
        })
        .collect()
}

/// What Slurm says about the sweep's runs.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SlurmView {
    pub jobs: Vec<JobRecord>,
    /// Run index → Slurm state of its newest task (`PENDING`, `RUNNING`, `COMPLETED`, `FAILED`, ...).
    pub states: BTreeMap<usize, String>,
    /// Why some of Slurm's view is missing (no `squeue`, accounting disabled, ...).
    pub notes: Vec<String>,
}

impl SlurmView {
    /// Asks `squeue` and `sacct` about the recorded jobs; `None` when the sweep was never submitted.
    pub fn query(sweep: &SweepDir) -> anyhow::Result<Option<SlurmView>> {
        let jobs = read_jobs(sweep)?;
        if jobs.is_empty() {
            return Ok(None);
        }
        let mut view = SlurmView {
            jobs,
            ..SlurmView::default()
        };
        let ids: Vec<&str> = view.jobs.iter().map(|j| j.job_id.as_str()).collect();
        // sacct knows finished tasks too, but only with accounting storage; squeue knows live ones.
        let mut tasks = BTreeMap::new();
        match run_tool(
            "sacct",
            &["-n", "-X", "-P", "-o", "JobID,State", "-j", &ids.join(",")],
        ) {
            Ok(text) => tasks.extend(parse_sacct(&text)),
            Err(note) => view.notes.push(note),
        }
        match run_tool("squeue", &["-h", "-r", "-o", "%F|%K|%T"]) {
            Ok(text) => tasks.extend(parse_squeue(&text)),
            Err(note) => view.notes.push(note),
        }
        for job in &view.jobs {
            for (task, index) in job.indices.iter().enumerate() {
                if let Some(state) = tasks.get(&(job.job_id.clone(), task)) {
                    view.states.insert(*index, state.clone());
                } else {
                    view.states.remove(index);
                }
            }
        }
        Ok(Some(view))
    }

    /// Whether Slurm has the run queued or running.
    pub fn is_active(&self, index: usize) -> bool {
        self.states.get(&index).is_some_and(|s| {
            matches!(
                s.as_str(),
                "PENDING" | "RUNNING" | "CONFIGURING" | "COMPLETING"
            )
        })
    }
}

fn run_tool(tool: &str, args: &[&str]) -> Result<String, String> {
    let output = Command::new(tool)
        .args(args)
        .output()
        .map_err(|e| format!("{tool} not available ({e}); its view of the jobs is not shown"))?;
    if !output.status.success() {
        return Err(format!(
            "{tool} failed: {}",
            String::from_utf8_lossy(&output.stderr).trim()
        ));
    }
    Ok(String::from_utf8_lossy(&output.stdout).into_owned())
}

/// `squeue -h -r -o '%F|%K|%T'` lines: array job id, task id, state.
fn parse_squeue(text: &str) -> BTreeMap<(String, usize), String> {
    text.lines()
        .filter_map(|line| {
            let mut fields = line.trim().split('|');
            let job = fields.next()?.to_string();
            let task = fields.next()?.parse().ok()?;
            let state = fields.next()?.to_string();
            Some(((job, task), state))
        })
        .collect()
}

/// `sacct -n -X -P -o JobID,State` lines: `<job>_<task>|<state>` (pending ranges `<job>_[0-3]` are left to
/// squeue). States such as `CANCELLED by 0` keep their first word.
fn parse_sacct(text: &str) -> BTreeMap<(String, usize), String> {
    text.lines()
        .filter_map(|line| {
            let (id, state) = line.trim().split_once('|')?;
            let (job, task) = id.split_once('_')?;
            let task = task.parse().ok()?;
            let state = state.split_whitespace().next()?.to_string();
            Some(((job.to_string(), task), state))
        })
        .collect()
}

/// Single-quotes a word for bash.
fn shell_quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn queue_listings_parse() {
        let squeue = parse_squeue("12|0|RUNNING\n12|3|PENDING\nbad line\n13|N/A|PENDING\n");
        assert_eq!(squeue.len(), 2);
        assert_eq!(squeue[&("12".into(), 3)], "PENDING");
        let sacct =
            parse_sacct("12_0|COMPLETED\n12_1|CANCELLED by 0\n12_[2-3]|PENDING\n12|RUNNING\n");
        assert_eq!(sacct.len(), 2);
        assert_eq!(sacct[&("12".into(), 1)], "CANCELLED");
    }

    #[test]
    fn quoting_survives_quotes() {
        assert_eq!(shell_quote("/a b/it's"), r"'/a b/it'\''s'");
    }
}
