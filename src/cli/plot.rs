//! `coordigraph plot RUNS... --out FILE.svg|png [--band min-max|std] [--variant KEY]...`.

use std::path::PathBuf;

use clap::Args;

use crate::experiment::curves::{load_curve, panels, BandKind, RunCurve};
use crate::experiment::plot::{draw_figure, FigureFormat};
use crate::experiment::sweep::expand_run_dirs;
use crate::experiment::table::variant_labels;

#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Run directories, sweep directories or directories of runs or records (their finished runs).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// The figure to write: .svg or .png.
    #[arg(long)]
    out: PathBuf,
    /// The band around the mean over seeds.
    #[arg(long, value_enum, default_value = "min-max")]
    band: BandKind,
    /// A config key whose value gets curves of its own, e.g. `--variant policy.subequivariant` (repeatable).
    #[arg(long = "variant", value_name = "KEY")]
    variants: Vec<String>,
}

pub fn run(args: PlotArgs) -> anyhow::Result<()> {
    FigureFormat::of(&args.out)?;
    let (dirs, notes) = expand_run_dirs(&args.runs)?;
    for note in notes {
        eprintln!("note: {note}");
    }
    let labels = variant_labels(&dirs, &args.variants)?;
    let curves = dirs
        .iter()
        .zip(labels)
        .map(|(dir, variant)| {
            Ok(RunCurve {
                variant,
                ..load_curve(dir)?
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let panels = panels(&curves, args.band)?;
    draw_figure(&panels, args.band, &args.out)?;
    let models: usize = panels.iter().map(|p| p.bands.len()).sum();
    println!(
        "{}: {} panel(s), {models} curve(s) from {} run(s)",
        args.out.display(),
        panels.len(),
        curves.len()
    );
    Ok(())
}
