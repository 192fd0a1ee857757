//! `coordigraph plot RUNS... --out FILE.svg|png [--metric NAME] [--band min-max|std] [--variant KEY]...`, or with `--profile
//! [--bootstrap N] [--seed S]` the statistics figure: performance profiles and aggregate IQM intervals.

use std::path::PathBuf;

use clap::Args;

use crate::report::comparison::{model_runs, normalised_runs, profiles, MIN_RUNS};
use crate::report::curves::{load_curve, panels, BandKind, RunCurve};
use crate::report::plot::{draw_figure, draw_profile_figure, FigureFormat};
use crate::report::stats::Bootstrap;
use crate::report::table::{load_summaries, variant_labels};
use crate::run::metrics::keys;
use crate::sweep::expand_run_dirs;

#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Run directories, sweep directories or directories of runs or records (their finished runs).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// The figure to write: .svg or .png.
    #[arg(long)]
    out: PathBuf,
    /// The band around the mean over seeds.
    #[arg(
        long,
        value_enum,
        default_value = "min-max",
        conflicts_with = "profile"
    )]
    band: BandKind,
    /// The column of metrics.csv to draw against environment steps: `eval_return_mean` (evaluation return, the
    /// last point a finished run's final evaluation) or a training diagnostic such as `approx_kl`,
    /// `clip_fraction`, `grad_norm`, `explained_variance`, `value_loss`, `mean_log_std`, `gram_norm_l0`.
    #[arg(
        long,
        value_name = "NAME",
        default_value = keys::EVAL_RETURN_MEAN,
        conflicts_with = "profile"
    )]
    metric: String,
    /// A config key whose value gets curves of its own, e.g. `--variant policy.subequivariant` (repeatable).
    #[arg(long = "variant", value_name = "KEY")]
    variants: Vec<String>,
    /// Instead of learning curves, the final scores' statistics: each model's performance profile (fraction of
    /// runs whose score, normalised by the paper's traditional-graph mean, is above τ) with a bootstrap band, and
    /// its aggregate IQM with a 95% interval (docs/statistics.md).
    #[arg(long)]
    profile: bool,
    /// Bootstrap resamples per band and interval (with --profile).
    #[arg(long, value_name = "N", default_value_t = Bootstrap::DEFAULT_RESAMPLES, requires = "profile")]
    bootstrap: usize,
    /// Seed of the bootstrap resampling (with --profile).
    #[arg(long, value_name = "S", default_value_t = Bootstrap::DEFAULT_SEED, requires = "profile")]
    seed: u64,
}

pub fn run(args: PlotArgs) -> anyhow::Result<()> {
    FigureFormat::of(&args.out)?;
    let (dirs, notes) = expand_run_dirs(&args.runs)?;
    for note in notes {
        eprintln!("note: {note}");
    }
    let labels = variant_labels(&dirs, &args.variants)?;
    if args.profile {
        return profile(&args, &dirs, &labels);
    }
    let curves = dirs
        .iter()
        .zip(labels)
        .map(|(dir, variant)| {
            Ok(RunCurve {
                variant,
                ..load_curve(dir, &args.metric)?
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let panels = panels(&curves, args.band)?;
    let y_desc = match args.metric.as_str() {
        keys::EVAL_RETURN_MEAN => "evaluation return",
        other => other,
    };
    draw_figure(&panels, args.band, y_desc, &args.out)?;
    let models: usize = panels.iter().map(|p| p.bands.len()).sum();
    println!(
        "{}: {} panel(s), {models} curve(s) from {} run(s)",
        args.out.display(),
        panels.len(),
        curves.len()
    );
    Ok(())
}

/// `plot --profile`.
fn profile(args: &PlotArgs, dirs: &[PathBuf], labels: &[String]) -> anyhow::Result<()> {
    let bootstrap = Bootstrap::new(args.bootstrap, args.seed)
        .map_err(|e| anyhow::anyhow!("--bootstrap: {e}"))?;
    let summaries = load_summaries(dirs)?;
    let (_, models) = model_runs(&summaries, labels)?;
    let (normalised, notes) = normalised_runs(&models);
    for note in notes {
        eprintln!("note: {note}");
    }
    if normalised.is_empty() {
        anyhow::bail!(
            "nothing to plot: no model has at least {MIN_RUNS} runs on an agent of the paper's Table 2 (the \
             profiles' scores are normalised by its traditional-graph mean)"
        );
    }
    let (taus, profiles) = profiles(&normalised, &bootstrap);
    draw_profile_figure(&taus, &profiles, &args.out)?;
    let envs: std::collections::BTreeSet<&str> = normalised
        .iter()
        .flat_map(|m| m.by_env.iter().map(|(e, _)| e.as_str()))
        .collect();
    println!(
        "{}: performance profiles and aggregate IQM of {} model(s), {} run(s) on {} agent(s) (scores normalised \
         by the paper's traditional-graph mean; {} bootstrap resamples, seed {})",
        args.out.display(),
        profiles.len(),
        profiles.iter().map(|p| p.runs).sum::<usize>(),
        envs.len(),
        bootstrap.resamples(),
        bootstrap.seed()
    );
    Ok(())
}
