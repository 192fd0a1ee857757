//! The direction table (`coordigraph table --headings`): for each agent and model (and variant label), the mean
//! ± std over its runs of each run's mean return at each target heading, read from the runs' `headings.json`
//! (`eval --headings --save`), and the ratio of its worst heading to its best. A policy whose return does not
//! depend on the heading it is told (and turned to) has a ratio near 1.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::bail;

use super::paper::{env_rank, model_name, model_rank};
use super::stats::mean_std;
use super::table::{load_summaries, variant_labels, variant_name};
use crate::run::headings::HeadingsRecord;

/// (agent, policy kind, variant label): one row.
type RowKey = (String, String, String);

/// The table of the runs in `dirs`, one row group per model and combination of the `variants` keys.
pub fn headings_table(dirs: &[PathBuf], variants: &[String]) -> anyhow::Result<String> {
    let summaries = load_summaries(dirs)?;
    let labels = variant_labels(dirs, variants)?;
    let mut first: Option<(PathBuf, HeadingsRecord)> = None;
    let mut rows: BTreeMap<RowKey, Vec<(u64, HeadingsRecord)>> = BTreeMap::new();
    for ((dir, summary), label) in dirs.iter().zip(&summaries).zip(labels) {
        let record = HeadingsRecord::load(dir)?;
        match &first {
            None => first = Some((dir.clone(), record.clone())),
            Some((first_dir, reference)) => {
                if record.degrees() != reference.degrees()
                    || record.episodes != reference.episodes
                    || record.deterministic != reference.deterministic
                {
                    bail!(
                        "{} and {} were evaluated differently (headings {:?} vs {:?}, {} vs {} episodes, \
                         deterministic {} vs {}): a table compares one evaluation; evaluate them alike",
                        first_dir.display(),
                        dir.display(),
                        reference.degrees(),
                        record.degrees(),
                        reference.episodes,
                        record.episodes,
                        reference.deterministic,
                        record.deterministic
                    );
                }
            }
        }
        let env = record.env.clone().unwrap_or_else(|| summary.env.clone());
        let runs = rows
            .entry((env, summary.policy.clone(), label))
            .or_default();
        if let Some((seed, _)) = runs.iter().find(|(seed, _)| *seed == summary.seed) {
            bail!(
                "two {} runs on {} with seed {seed} in one row (the second is {}); name the config keys \
                 they differ in with --variant",
                summary.policy,
                summary.env,
                dir.display()
            );
        }
        runs.push((summary.seed, record));
    }
    let Some((_, reference)) = first else {
        bail!("no runs to tabulate");
    };
    let mut ordered: Vec<(RowKey, Vec<(u64, HeadingsRecord)>)> = rows.into_iter().collect();
    ordered.sort_by(|((ea, pa, va), _), ((eb, pb, vb), _)| {
        (env_rank(ea), model_rank(pa), va).cmp(&(env_rank(eb), model_rank(pb), vb))
    });

    let kind = if reference.deterministic {
        "deterministic"
    } else {
        "stochastic"
    };
    let mut header = vec![
        "agent".to_string(),
        "model".to_string(),
        "seeds".to_string(),
    ];
    header.extend(reference.degrees().iter().map(|d| format!("{d}°")));
    header.push("worst / best".to_string());
    let mut text = String::new();
    let line = |cells: &[String]| format!("| {} |\n", cells.join(" | "));
    text += &line(&header);
    text += &format!("|{}\n", "---|".repeat(header.len()));
    for ((env, policy, variant), mut runs) in ordered {
        runs.sort_by_key(|(seed, _)| *seed);
        let seeds: Vec<String> = runs.iter().map(|(seed, _)| format!("s{seed}")).collect();
        let mut cells = vec![
            env,
            variant_name(model_name(&policy), &variant),
            seeds.join(" "),
        ];
        let mut means = Vec::new();
        for column in 0..reference.headings.len() {
            let values: Vec<f64> = runs
                .iter()
                .map(|(_, record)| record.headings[column].mean)
                .collect();
            let (mean, std) = mean_std(&values).expect("a row has at least one run");
            means.push(mean);
            cells.push(format!("{mean:.1} ± {std:.1}"));
        }
        let worst = means.iter().copied().fold(f64::INFINITY, f64::min);
        let best = means.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        // A ratio of returns means something only when both are positive.
        cells.push(if worst > 0.0 && best > 0.0 {
            format!("{:.2}", worst / best)
        } else {
            "–".to_string()
        });
        text += &line(&cells);
    }
    // After a blank line, as the statistics follow Table 2: the table alone is the output's first block.
    text += &format!(
        "\nEach cell: the mean ± std over the row's seeds of each run's mean return over {} {kind} episodes at \
         that heading, the body turned alike.\n",
        reference.episodes
    );
    Ok(text)
}
