//! `coordigraph sweep --backend slurm` end to end against a real one-node Slurm cluster started from Debian's
//! packages by scripts/slurm/start-local.sh (docs/sources.md §8): submit a tiny sweep (2 runs), wait for the job array,
//! then check the run directories, `sweep status` and the table built from the runs. The daemons are stopped
//! afterwards, also when the test fails. Needs root (it installs and starts the daemons); without it the test
//! fails with start-local.sh's message.

use crate::sweep_common;

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::json;
use sweep_common::*;

/// The cluster; stopping it on drop covers panics too.
struct LocalSlurm {
    state: PathBuf,
}

impl LocalSlurm {
    fn start(state: &Path) -> LocalSlurm {
        let cluster = LocalSlurm {
            state: state.to_path_buf(),
        };
        let (ctld, slurmd) = (free_port(), free_port());
        let output = Command::new("bash")
            .arg(repo("scripts/slurm/start-local.sh"))
            .arg(state)
            .args([ctld.to_string(), slurmd.to_string()])
            .output()
            .expect("run scripts/slurm/start-local.sh");
        assert!(
            output.status.success(),
            "could not start the local Slurm cluster (the Slurm test needs root and Debian's slurmctld, slurmd, \
             slurm-client and munge packages):\n{}{}",
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        );
        cluster
    }

    fn conf(&self) -> PathBuf {
        self.state.join("slurm.conf")
    }
}

impl Drop for LocalSlurm {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(repo("scripts/slurm/stop-local.sh"))
            .arg(&self.state)
            .status();
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn a_sweep_runs_as_a_slurm_job_array() {
    let tmp = tempfile::tempdir().unwrap();
    let cluster = LocalSlurm::start(&tmp.path().join("slurm"));
    let file = tiny_sweep(tmp.path(), 3, json!({}));
    let out = tmp.path().join("sweep");
    let slurm = |args: &[&str]| {
        let mut command = command(args);
        command.env("SLURM_CONF", cluster.conf());
        command.output().unwrap()
    };
    let submitted = ok(&slurm(&[
        "sweep",
        "--config",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "slurm",
    ]));
    assert!(
        submitted.contains("submitted job") && submitted.contains("(2 tasks;"),
        "{submitted}"
    );
    let jobs = read(&out.join("slurm/jobs.jsonl"));
    let record: serde_json::Value = serde_json::from_str(jobs.lines().next().unwrap()).unwrap();
    let job_id = record["job_id"].as_str().unwrap().to_string();
    assert_eq!(record["indices"], json!([0, 1]));
    let script = read(&out.join("slurm/job-0.sh"));
    assert!(
        script.contains("#SBATCH --cpus-per-task=1") && script.contains("#SBATCH --time=00:10:00"),
        "{script}"
    );

    // Slurm's view appears in the status while the array is queued or running.
    let first = ok(&slurm(&["sweep", "status", out.to_str().unwrap()]));
    assert!(first.contains(&format!("slurm jobs: {job_id}")), "{first}");

    let start = Instant::now();
    let finished = |dir: &str| out.join("runs").join(dir).join("summary.json").is_file();
    while !(finished("hopper-mlp-s0") && finished("hopper-mlp-s1")) {
        let status = ok(&slurm(&["sweep", "status", out.to_str().unwrap()]));
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "the job array did not finish in 5 minutes:\n{status}\nslurm output: {:?}",
            std::fs::read_dir(out.join("slurm")).map(|d| d.count())
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    // Each task wrote its Slurm output file and trained into the sweep's run directory.
    for task in 0..2 {
        let log = read(&out.join(format!("slurm/{job_id}_{task}.out")));
        assert!(
            log.contains("finished, average reward"),
            "task {task}:\n{log}"
        );
    }
    let status = ok(&slurm(&["sweep", "status", out.to_str().unwrap()]));
    assert!(status.contains("2 runs: 2 finished"), "{status}");
    assert!(
        status.contains("3/3") && status.contains("3072/3072"),
        "{status}"
    );
    let table = ok(&coordigraph(&["table", out.to_str().unwrap()]));
    assert!(
        table.contains("| MLP run 1 |") && table.contains("(s0)"),
        "{table}"
    );
    assert!(
        table.contains("| MLP run 2 |") && table.contains("(s1)"),
        "{table}"
    );
    assert!(table.contains("| MLP mean ± std |"), "{table}");

    // Resubmitting a finished sweep submits nothing.
    let again = ok(&slurm(&[
        "sweep",
        "--config",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "slurm",
    ]));
    assert!(again.contains("nothing to submit"), "{again}");
}
