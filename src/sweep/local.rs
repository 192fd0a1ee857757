//! The local backend: runs a sweep's unfinished runs on this machine, `jobs` at a time, each in its own process
//! (`coordigraph sweep run-one DIR --index I`, the same unit a Slurm task runs) with its output in
//! `<sweep>/logs/<run>.log`. Jobs × threads per run must fit the machine's cores.

use std::fs::OpenOptions;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context};

use super::plan::{SweepDir, SweepPlan};
use crate::run::train::{load_summary, SUMMARY_JSON};

/// How one run ended in this invocation.
#[derive(Debug, Clone, PartialEq)]
pub enum TaskStatus {
    /// It had finished before the sweep started.
    AlreadyFinished,
    /// Trained to the end; the average reward of its final evaluation.
    Finished { final_return: f64 },
    /// The process failed; its last log line says why.
    Failed { status: String, last_line: String },
}

#[derive(Debug, Clone, PartialEq)]
pub struct TaskReport {
    pub index: usize,
    pub name: String,
    pub status: TaskStatus,
    pub seconds: f64,
    pub log: PathBuf,
}

/// The machine's cores as the standard library sees them (cgroup limits included).
pub fn available_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// As many workers as fit the cores at `threads` each (at least one).
pub fn default_jobs(threads: usize, cores: usize) -> usize {
    (cores / threads.max(1)).max(1)
}

/// Refuses `jobs` workers of `threads` threads each when they need more than `cores` cores.
pub fn check_core_budget(jobs: usize, threads: usize, cores: usize) -> anyhow::Result<()> {
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    if threads > cores {
        bail!(
            "run.threads {threads} alone exceeds this machine's {cores} cores; lower run.threads (e.g. in the \
             sweep's `set`)"
        );
    }
    if jobs * threads > cores {
        bail!(
            "--jobs {jobs} × run.threads {threads} = {} threads, but this machine has {cores} cores; use --jobs {} \
             or fewer run.threads (a run with run.threads 0 uses every core)",
            jobs * threads,
            default_jobs(threads, cores),
        );
    }
    Ok(())
}

/// Trains every unfinished run of `plan` in `sweep`, `jobs` processes of `exe` at a time, and reports each.
pub fn run_local(
    sweep: &SweepDir,
    plan: &SweepPlan,
    exe: &Path,
    jobs: usize,
) -> anyhow::Result<Vec<TaskReport>> {
    check_core_budget(jobs, plan.max_threads(), available_cores())?;
    let logs = sweep.path().join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    let mut reports: Vec<TaskReport> = Vec::new();
    let mut todo = Vec::new();
    for run in &plan.runs {
        if sweep.run_dir(run).join(SUMMARY_JSON).is_file() {
            reports.push(TaskReport {
                index: run.index,
                name: run.name.clone(),
                status: TaskStatus::AlreadyFinished,
                seconds: 0.0,
                log: sweep.log_path(run),
            });
        } else {
            todo.push(run.index);
        }
    }
    println!(
        "sweep {}: {} runs, {} finished before, {} to train with {jobs} job(s) × {} thread(s)",
        plan.name,
        plan.runs.len(),
        reports.len(),
        todo.len(),
        plan.max_threads()
    );
    let next = AtomicUsize::new(0);
    let done = Mutex::new(reports);
    let total = todo.len();
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(total) {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(&index) = todo.get(k) else { break };
                let report = run_task(sweep, plan, exe, index);
                let mut done = done
                    .lock()
                    .expect("no worker panics while holding the lock");
                let finished = done
                    .iter()
                    .filter(|r| r.status != TaskStatus::AlreadyFinished)
                    .count()
                    + 1;
                println!("[{finished}/{total}] {}", describe(&report));
                done.push(report);
            });
        }
    });
    let mut reports = done.into_inner().expect("workers have finished");
    reports.sort_by_key(|r| r.index);
    Ok(reports)
}

fn describe(report: &TaskReport) -> String {
    match &report.status {
        TaskStatus::AlreadyFinished => format!("{}: finished before", report.name),
        TaskStatus::Finished { final_return } => format!(
            "{}: finished, average reward {final_return:.1} ({:.0} s)",
            report.name, report.seconds
        ),
        TaskStatus::Failed { status, last_line } => format!(
            "{}: FAILED ({status}) after {:.0} s: {last_line} (log: {})",
            report.name,
            report.seconds,
            report.log.display()
        ),
    }
}

/// Runs one child process for run `index`, its stdout and stderr appended to the run's log.
fn run_task(sweep: &SweepDir, plan: &SweepPlan, exe: &Path, index: usize) -> TaskReport {
    let run = &plan.runs[index];
    let log = sweep.log_path(run);
    let start = Instant::now();
    let status = spawn_and_wait(sweep, exe, index, &log);
    let seconds = start.elapsed().as_secs_f64();
    let status = match status {
        Ok(exit) if exit.success() => match load_summary(&sweep.run_dir(run)) {
            Ok(summary) => TaskStatus::Finished {
                final_return: summary.final_return_mean,
            },
            Err(error) => TaskStatus::Failed {
                status: "exit 0".into(),
                last_line: format!("{error:#}"),
            },
        },
        Ok(exit) => TaskStatus::Failed {
            status: exit.to_string(),
            last_line: last_line(&log),
        },
        Err(error) => TaskStatus::Failed {
            status: "not started".into(),
            last_line: format!("{error:#}"),
        },
    };
    TaskReport {
        index,
        name: run.name.clone(),
        status,
        seconds,
        log,
    }
}

fn spawn_and_wait(
    sweep: &SweepDir,
    exe: &Path,
    index: usize,
    log: &Path,
) -> anyhow::Result<std::process::ExitStatus> {
    let mut file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("cannot open {}", log.display()))?;
    writeln!(
        file,
        "== {} sweep run-one {} --index {index}",
        chrono::Local::now().to_rfc3339(),
        sweep.path().display()
    )?;
    let stderr = file.try_clone()?;
    Command::new(exe)
        .args(["sweep", "run-one"])
        .arg(sweep.path())
        .args(["--index", &index.to_string()])
        .stdin(Stdio::null())
        .stdout(file)
        .stderr(stderr)
        .status()
        .with_context(|| format!("cannot start {}", exe.display()))
}

/// The last non-empty line of a log (where a failing run prints its error).
fn last_line(log: &Path) -> String {
    std::fs::File::open(log)
        .ok()
        .and_then(|file| {
            std::io::BufReader::new(file)
                .lines()
                .map_while(Result::ok)
                .filter(|line| !line.trim().is_empty())
                .last()
        })
        .unwrap_or_else(|| "(empty log)".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_core_budget_is_enforced() {
        check_core_budget(2, 1, 2).unwrap();
        check_core_budget(1, 2, 2).unwrap();
        let error = check_core_budget(2, 2, 2).unwrap_err().to_string();
        assert!(
            error.contains(
                "--jobs 2 × run.threads 2 = 4 threads, but this machine has 2 cores; use --jobs 1"
            ),
            "{error}"
        );
        assert!(check_core_budget(0, 1, 2).is_err());
        let error = check_core_budget(1, 4, 2).unwrap_err().to_string();
        assert!(error.contains("run.threads 4 alone exceeds"), "{error}");
        assert_eq!(default_jobs(1, 2), 2);
        assert_eq!(default_jobs(2, 2), 1);
        assert_eq!(default_jobs(4, 2), 1);
    }
}
