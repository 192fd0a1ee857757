//! Learning-curve figures (`coordigraph plot`): one panel per agent, one colour per model (and variant), the mean
//! over seeds as a line and the band over seeds shaded; SVG or PNG by the file's extension. Drawn with `plotters`;
//! labels use a TrueType font found on the system (DejaVu Sans from Debian's `fonts-dejavu-core`, or
//! `COORDIGRAPH_FONT`). With `--profile`, the statistics figure instead: performance profiles and aggregate IQM
//! intervals of normalised scores ([`draw_profile_figure`], docs/statistics.md).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{bail, Context};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::comparison::Profile;
use super::curves::{Band, BandKind, Panel};
use super::paper::model_name;
use super::table::variant_name;

/// Decimals for axis labels over a span of `range`: none from 20 up, enough for two significant digits of a
/// tenth of the span below.
fn label_decimals(range: f64) -> usize {
    if !(range.is_finite() && range > 0.0) || range >= 20.0 {
        return 0;
    }
    (1.0 - (range / 10.0).log10()).floor().clamp(0.0, 8.0) as usize
}

/// `y`, or 0 when it prints as zero at `decimals` (so no label reads "-0.000").
fn round_to_zero(y: f64, decimals: usize) -> f64 {
    if y.abs() < 0.5 * 10f64.powi(-(decimals as i32)) {
        0.0
    } else {
        y
    }
}

/// Pixels per panel.
const PANEL_SIZE: (u32, u32) = (520, 380);
const MAX_COLUMNS: usize = 3;
/// Where Debian and other distributions put DejaVu Sans.
const FONT_CANDIDATES: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];
const FONT_ENV: &str = "COORDIGRAPH_FONT";

/// The figure's file format, from its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FigureFormat {
    Svg,
    Png,
}

impl FigureFormat {
    pub fn of(path: &Path) -> anyhow::Result<FigureFormat> {
        match path.extension().and_then(|e| e.to_str()) {
            Some(ext) if ext.eq_ignore_ascii_case("svg") => Ok(FigureFormat::Svg),
            Some(ext) if ext.eq_ignore_ascii_case("png") => Ok(FigureFormat::Png),
            _ => bail!(
                "--out {}: the figure's name must end in .svg or .png",
                path.display()
            ),
        }
    }
}

/// Draws `panels` into `path` (SVG or PNG by extension), `y_desc` naming what the curves show.
pub fn draw_figure(
    panels: &[Panel],
    band: BandKind,
    y_desc: &str,
    path: &Path,
) -> anyhow::Result<()> {
    if panels.is_empty() {
        bail!("nothing to plot");
    }
    let format = FigureFormat::of(path)?;
    register_font()?;
    let columns = panels.len().min(MAX_COLUMNS);
    let rows = panels.len().div_ceil(columns);
    let size = (PANEL_SIZE.0 * columns as u32, PANEL_SIZE.1 * rows as u32);
    let drawn = match format {
        FigureFormat::Svg => draw_on(
            SVGBackend::new(path, size).into_drawing_area(),
            panels,
            (band, y_desc),
            (rows, columns),
        ),
        FigureFormat::Png => draw_on(
            BitMapBackend::new(path, size).into_drawing_area(),
            panels,
            (band, y_desc),
            (rows, columns),
        ),
    };
    drawn.with_context(|| format!("cannot draw {}", path.display()))
}

fn draw_on<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    panels: &[Panel],
    band: (BandKind, &str),
    grid: (usize, usize),
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let fail = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e}");
    root.fill(&WHITE).map_err(fail)?;
    let areas = root.split_evenly(grid);
    for (area, panel) in areas.iter().zip(panels) {
        draw_panel(area, panel, band).map_err(fail)?;
    }
    root.present().map_err(fail)?;
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    (band, y_desc): (BandKind, &str),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let x_max = panel
        .bands
        .iter()
        .flat_map(|b| b.steps.iter().copied())
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    let (y_min, y_max) = panel
        .bands
        .iter()
        .flat_map(|b| b.low.iter().chain(&b.high).copied())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    let range = y_max - y_min;
    // Returns span hundreds, diagnostics such as the KL hundredths: pad and label at the data's scale.
    let pad = if range > 0.0 {
        range * 0.05
    } else {
        (y_max.abs() * 0.05).max(1e-3)
    };
    let decimals = label_decimals(range + 2.0 * pad);
    let band_name = match band {
        BandKind::MinMax => "min–max",
        BandKind::Std => "± std",
    };
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!("{} (mean, {band_name} over seeds)", panel.env),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max * 1.02, (y_min - pad)..(y_max + pad))?;
    chart
        .configure_mesh()
        .x_desc("environment steps")
        .y_desc(y_desc)
        .x_label_formatter(&|x| steps_label(*x))
        .y_label_formatter(&|y| format!("{:.decimals$}", round_to_zero(*y, decimals)))
        .light_line_style(RGBColor(238, 238, 238))
        .label_style(("sans-serif", 12))
        .draw()?;
    for (i, curve) in panel.bands.iter().enumerate() {
        // A model's first band gets its fixed colour, its other variants colours of their own.
        let first_of_model = panel.bands[..i].iter().all(|b| b.policy != curve.policy);
        let color = if first_of_model {
            model_color(&curve.policy, i)
        } else {
            palette_color(i)
        };
        chart.draw_series(std::iter::once(Polygon::new(
            band_outline(curve),
            color.mix(0.2).filled(),
        )))?;
        let seeds = curve.seeds.len();
        let label = format!(
            "{} ({seeds} seed{})",
            variant_name(model_name(&curve.policy), &curve.variant),
            if seeds == 1 { "" } else { "s" }
        );
        chart
            .draw_series(LineSeries::new(
                curve
                    .steps
                    .iter()
                    .zip(&curve.mean)
                    .map(|(s, m)| (*s as f64, *m)),
                color.stroke_width(2),
            ))?
            .label(label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

/// Draws the statistics figure into `path` (SVG or PNG by extension): on the left each model's performance
/// profile over `taus` (the fraction of runs with normalised score above τ) with its bootstrap band, on the right
/// each model's aggregate IQM with its interval.
pub fn draw_profile_figure(taus: &[f64], profiles: &[Profile], path: &Path) -> anyhow::Result<()> {
    if profiles.is_empty() || taus.is_empty() {
        bail!("nothing to plot");
    }
    let format = FigureFormat::of(path)?;
    register_font()?;
    let size = (PANEL_SIZE.0 * 2, PANEL_SIZE.1);
    let drawn = match format {
        FigureFormat::Svg => draw_profiles_on(
            SVGBackend::new(path, size).into_drawing_area(),
            taus,
            profiles,
        ),
        FigureFormat::Png => draw_profiles_on(
            BitMapBackend::new(path, size).into_drawing_area(),
            taus,
            profiles,
        ),
    };
    drawn.with_context(|| format!("cannot draw {}", path.display()))
}

fn draw_profiles_on<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    taus: &[f64],
    profiles: &[Profile],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let fail = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e}");
    root.fill(&WHITE).map_err(fail)?;
    let areas = root.split_evenly((1, 2));
    let colors = profile_colors(profiles);
    draw_profile_panel(&areas[0], taus, profiles, &colors).map_err(fail)?;
    draw_iqm_panel(&areas[1], profiles, &colors).map_err(fail)?;
    root.present().map_err(fail)?;
    Ok(())
}

/// A model's first entry gets its fixed colour, its other variants colours of their own (as in the curves).
fn profile_colors(profiles: &[Profile]) -> Vec<RGBColor> {
    (0..profiles.len())
        .map(|i| {
            if profiles[..i].iter().all(|p| p.policy != profiles[i].policy) {
                model_color(&profiles[i].policy, i)
            } else {
                palette_color(i)
            }
        })
        .collect()
}

fn draw_profile_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    taus: &[f64],
    profiles: &[Profile],
    colors: &[RGBColor],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let x_max = taus.last().copied().unwrap_or(1.0).max(f64::MIN_POSITIVE);
    let mut chart = ChartBuilder::on(area)
        .caption(
            "Performance profiles (95% bootstrap band)",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max, 0.0..1.02)?;
    chart
        .configure_mesh()
        .x_desc("normalised score τ (÷ paper's traditional-graph mean)")
        .y_desc("fraction of runs with score > τ")
        .x_label_formatter(&|x| format!("{x:.1}"))
        .y_label_formatter(&|y| format!("{y:.1}"))
        .light_line_style(RGBColor(238, 238, 238))
        .label_style(("sans-serif", 12))
        .draw()?;
    for (profile, color) in profiles.iter().zip(colors) {
        let color = *color;
        let high = taus.iter().zip(&profile.band).map(|(t, b)| (*t, b.high));
        let low = taus
            .iter()
            .zip(&profile.band)
            .rev()
            .map(|(t, b)| (*t, b.low));
        chart.draw_series(std::iter::once(Polygon::new(
            high.chain(low).collect::<Vec<_>>(),
            color.mix(0.2).filled(),
        )))?;
        chart
            .draw_series(LineSeries::new(
                taus.iter().zip(&profile.fraction).map(|(t, f)| (*t, *f)),
                color.stroke_width(2),
            ))?
            .label(format!(
                "{} ({} runs, {} agent{})",
                profile.name,
                profile.runs,
                profile.envs,
                if profile.envs == 1 { "" } else { "s" }
            ))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

fn draw_iqm_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    profiles: &[Profile],
    colors: &[RGBColor],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (low, high) = profiles
        .iter()
        .flat_map(|p| [p.iqm_ci.low, p.iqm_ci.high, p.iqm])
        .fold((0.0f64, 1.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let pad = (high - low) * 0.05;
    let rows = profiles.len() as f64;
    let mut chart = ChartBuilder::on(area)
        .caption(
            "Aggregate IQM (95% stratified bootstrap CI)",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(20)
        // Bars in the upper half, the legend (each model's numbers) in the lower.
        .build_cartesian_2d((low - pad)..(high + pad), 0.0..2.0 * rows + 1.0)?;
    chart
        .configure_mesh()
        .x_desc("IQM of normalised scores")
        .x_label_formatter(&|x| format!("{x:.2}"))
        .y_labels(0)
        .disable_y_mesh()
        .light_line_style(RGBColor(238, 238, 238))
        .label_style(("sans-serif", 12))
        .draw()?;
    // The paper's traditional-graph mean, the unit of the normalised scores.
    chart.draw_series(LineSeries::new(
        [(1.0, 0.0), (1.0, 2.0 * rows + 1.0)],
        BLACK.mix(0.3).stroke_width(1),
    ))?;
    for (i, (profile, color)) in profiles.iter().zip(colors).enumerate() {
        let color = *color;
        // The first model on top, as in the table.
        let y = 2.0 * rows - i as f64;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [
                    (profile.iqm_ci.low, y - 0.3),
                    (profile.iqm_ci.high, y + 0.3),
                ],
                color.mix(0.35).filled(),
            )))?
            .label(format!(
                "{}: {:.3} [{:.3}, {:.3}]",
                profile.name, profile.iqm, profile.iqm_ci.low, profile.iqm_ci.high
            ))
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 20, y + 5)], color.mix(0.35).filled())
            });
        chart.draw_series(LineSeries::new(
            [(profile.iqm, y - 0.3), (profile.iqm, y + 0.3)],
            color.stroke_width(3),
        ))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

/// The band as a closed polygon: the high edge forward, the low edge back.
fn band_outline(band: &Band) -> Vec<(f64, f64)> {
    let high = band
        .steps
        .iter()
        .zip(&band.high)
        .map(|(s, v)| (*s as f64, *v));
    let low = band
        .steps
        .iter()
        .zip(&band.low)
        .rev()
        .map(|(s, v)| (*s as f64, *v));
    high.chain(low).collect()
}

/// The paper's models in fixed colours (so figures compare), others from a palette.
fn model_color(policy: &str, index: usize) -> RGBColor {
    match policy {
        "coordigraph" => RGBColor(214, 39, 40),
        "nervenet" => RGBColor(31, 119, 180),
        "mlp" => RGBColor(90, 90, 90),
        _ => palette_color(index),
    }
}

/// Colours for other models and variants: the rest of matplotlib's tab10, the paper's models' red, blue and grey
/// left out so that no curve passes for theirs.
const OTHER_COLORS: [RGBColor; 6] = [
    RGBColor(148, 103, 189),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

fn palette_color(index: usize) -> RGBColor {
    OTHER_COLORS[index % OTHER_COLORS.len()]
}

fn steps_label(steps: f64) -> String {
    match steps {
        s if s >= 1e6 => format!("{:.1}M", s / 1e6),
        s if s >= 1e3 => format!("{:.0}k", s / 1e3),
        s => format!("{s:.0}"),
    }
}

/// Registers the labels' font with plotters once per process.
fn register_font() -> anyhow::Result<()> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            let path = font_path()?;
            let bytes = std::fs::read(&path)
                .map_err(|e| format!("cannot read font {}: {e}", path.display()))?;
            // plotters keeps fonts for the life of the process.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).map_err(|_| {
                format!(
                    "{} is not a TrueType font plotters can read",
                    path.display()
                )
            })
        })
        .clone()
        .map_err(anyhow::Error::msg)
}

fn font_path() -> Result<PathBuf, String> {
    if let Some(path) = std::env::var_os(FONT_ENV) {
        let path = PathBuf::from(path);
        return if path.is_file() {
            Ok(path)
        } else {
            Err(format!("{FONT_ENV}={} is not a file", path.display()))
        };
    }
    FONT_CANDIDATES
        .iter()
        .map(PathBuf::from)
        .find(|p| p.is_file())
        .ok_or_else(|| {
            format!(
                "no font for the figure's labels: install DejaVu Sans (Debian: apt-get install fonts-dejavu-core) \
                 or set {FONT_ENV} to a .ttf file"
            )
        })
}

#[cfg(test)]
mod tests {
    #[test]
    fn axis_labels_have_the_decimals_of_their_span() {
        use super::{label_decimals, round_to_zero};
        assert_eq!(label_decimals(3000.0), 0, "returns");
        assert_eq!(label_decimals(15.0), 0);
        assert_eq!(label_decimals(5.0), 1);
        assert_eq!(label_decimals(0.05), 3, "a KL of 0.012 reads as 0.012");
        assert_eq!(label_decimals(0.0), 0);
        assert_eq!(label_decimals(f64::NAN), 0);
        assert_eq!(format!("{:.3}", round_to_zero(-0.0001, 3)), "0.000");
        assert_eq!(format!("{:.3}", round_to_zero(-0.002, 3)), "-0.002");
    }

    use super::*;

    #[test]
    fn formats_come_from_the_extension() {
        assert_eq!(
            FigureFormat::of(Path::new("a/b.svg")).unwrap(),
            FigureFormat::Svg
        );
        assert_eq!(
            FigureFormat::of(Path::new("b.PNG")).unwrap(),
            FigureFormat::Png
        );
        let error = FigureFormat::of(Path::new("b.pdf"))
            .unwrap_err()
            .to_string();
        assert!(error.contains("must end in .svg or .png"), "{error}");
        assert_eq!(steps_label(1_500_000.0), "1.5M");
        assert_eq!(steps_label(20_480.0), "20k");
    }
}
