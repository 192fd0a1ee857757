//! `coordigraph reproduce`: a run or record trained again from its own config, and its metrics compared.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;

use crate::run::{reproduce, Reproduction};

#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// A finished run or its record (config.json, metrics.csv, summary.json), e.g. results/table2/hopper-mlp-s0.
    record: PathBuf,
    /// Where to train the new run (default runs/reproduce/<the record's name>). A run already there with the same
    /// config is resumed, or compared as it is if it has finished.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker threads for the new run (0: every core; default: the record's). Results do not depend on them.
    #[arg(long)]
    threads: Option<usize>,
}

pub fn run(args: ReproduceArgs) -> anyhow::Result<()> {
    let out = match args.out {
        Some(out) => out,
        None => {
            let Some(name) = args.record.file_name() else {
                bail!(
                    "{} names no run directory; give the record's own path or --out",
                    args.record.display()
                );
            };
            PathBuf::from("runs").join("reproduce").join(name)
        }
    };
    println!("reproducing {} in {}", args.record.display(), out.display());
    let result = reproduce(&args.record, &out, args.threads)?;
    let verdict = describe(&result);
    if result.reproduced() {
        println!("{}: reproduced: {verdict}", args.record.display());
        Ok(())
    } else {
        bail!("{}: not reproduced: {verdict}", args.record.display())
    }
}

fn describe(result: &Reproduction) -> String {
    let m = &result.metrics;
    let mut text = match &m.first_difference {
        None if m.identical() => format!(
            "metrics.csv identical over {} in the {} columns both log",
            iterations(m.record_rows),
            m.shared_columns
        ),
        None => format!(
            "metrics.csv identical over the {} both have in the {} columns both log, but the record has {} rows \
             and the new run {}",
            iterations(m.identical_rows),
            m.shared_columns,
            m.record_rows,
            m.run_rows
        ),
        Some(d) => {
            let value = |v: Option<f64>| v.map_or_else(|| "empty".to_string(), |v| v.to_string());
            format!(
                "metrics.csv identical over the first {}; at iteration {} `{}` is {} in the record and {} in the \
                 new run",
                iterations(m.identical_rows),
                d.iteration,
                d.column,
                value(d.record),
                value(d.run)
            )
        }
    };
    let mut only = Vec::new();
    if !m.only_in_run.is_empty() {
        only.push(format!("only in the new run: {}", m.only_in_run.join(", ")));
    }
    if !m.only_in_record.is_empty() {
        only.push(format!(
            "only in the record: {}",
            m.only_in_record.join(", ")
        ));
    }
    if !only.is_empty() {
        text.push_str(&format!(" ({})", only.join("; ")));
    }
    text.push_str(&format!(
        "; final return {:.1} ± {:.1} over {} episodes, the record's {:.1} ± {:.1} over {}",
        result.run.final_return_mean,
        result.run.final_return_std,
        result.run.final_returns.len(),
        result.record.final_return_mean,
        result.record.final_return_std,
        result.record.final_returns.len()
    ));
    text
}

fn iterations(n: usize) -> String {
    if n == 1 {
        "1 iteration".to_string()
    } else {
        format!("{n} iterations")
    }
}
