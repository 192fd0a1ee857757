//! The reward-regression reference (`tests/regression/expected.json`): per cell (agent/model) the reference
//! average reward, the tolerance below it that still passes, and the measurements behind the tolerance.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use serde::{Deserialize, Serialize};

use crate::report::stats::sample_std;

/// Tolerance = max([`SPREAD_MULTIPLE`] × the sample std over seeds, [`MIN_FRACTION`] × |reference|).
///
/// A change to the code that alters the random streams makes a regression run behave like another seed, so the
/// spread between seeds is the noise a real regression must stand out from: three standard deviations keep
/// false alarms rare even with a spread estimated from three seeds, and the floor of 10% keeps a cell whose seeds
/// happened to agree closely from failing on any change at all.
pub const SPREAD_MULTIPLE: f64 = 3.0;
pub const MIN_FRACTION: f64 = 0.10;

pub fn tolerance_rule() -> String {
    format!(
        "tolerance = max({SPREAD_MULTIPLE} × sample std of the final average reward over the `spread` seeds, \
         {MIN_FRACTION} × |reference|); a cell fails when ours < reference − tolerance"
    )
}

/// The whole reference file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Expected {
    /// Free text: how the references and tolerances were measured (machine, load, what was checked).
    #[serde(default)]
    pub notes: Vec<String>,
    /// How tolerances follow from the spread (written by `--update`).
    #[serde(default)]
    pub tolerance_rule: String,
    /// `<env>/<policy kind>` → its reference.
    pub cells: BTreeMap<String, ExpectedCell>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpectedCell {
    /// The config's file name in the regression folder.
    pub config: String,
    /// Average reward (mean return of the final evaluation) of the config's own seed.
    pub reference: f64,
    pub tolerance: f64,
    /// The seed-to-seed spread the tolerance was chosen from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spread: Option<Spread>,
    /// Wall-clock seconds of the reference run when it was measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seconds: Option<f64>,
}

/// Average rewards of the same config over several seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spread {
    pub seeds: Vec<u64>,
    pub returns: Vec<f64>,
    pub sample_std: f64,
}

impl Spread {
    /// The spread of `returns` (by seed); `None` with fewer than two seeds.
    pub fn of(seeds: Vec<u64>, returns: Vec<f64>) -> Option<Spread> {
        let sample_std = sample_std(&returns)?;
        Some(Spread {
            seeds,
            returns,
            sample_std,
        })
    }

    /// The tolerance this spread gives a cell with `reference`.
    pub fn tolerance(&self, reference: f64) -> f64 {
        (SPREAD_MULTIPLE * self.sample_std).max(MIN_FRACTION * reference.abs())
    }
}

impl ExpectedCell {
    /// reference − tolerance: the lowest passing result.
    pub fn floor(&self) -> f64 {
        self.reference - self.tolerance
    }
}

impl Expected {
    pub fn load(path: &Path) -> anyhow::Result<Expected> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the regression reference {}", path.display()))?;
        let value: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{}: not valid JSON", path.display()))?;
        let expected: Expected = crate::sweep::spec::typed(value)
            .map_err(|message| anyhow::anyhow!("{}: {message}", path.display()))?;
        for (name, cell) in &expected.cells {
            if !(cell.tolerance.is_finite() && cell.tolerance >= 0.0 && cell.reference.is_finite())
            {
                anyhow::bail!(
                    "{}: cells.{name}: reference and tolerance must be finite and tolerance ≥ 0",
                    path.display()
                );
            }
        }
        Ok(expected)
    }

    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("cannot create {}", parent.display()))?;
        }
        let text = serde_json::to_string_pretty(self).expect("the reference serialises") + "\n";
        // Atomic: an interrupted update leaves the old reference, never half a file.
        crate::run::atomic_file::write_atomic(path, text.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))
    }
}

/// The changes from `old` to `new`, one line per cell that changed, was added or was removed.
pub fn diff(old: &Expected, new: &Expected) -> String {
    let mut out = String::new();
    for (name, cell) in &new.cells {
        match old.cells.get(name) {
            None => {
                let _ = writeln!(
                    out,
                    "+ {name}: reference {:.1}, tolerance {:.1} (new cell)",
                    cell.reference, cell.tolerance
                );
            }
            Some(before)
                if before.reference != cell.reference || before.tolerance != cell.tolerance =>
            {
                let _ = writeln!(
                    out,
                    "~ {name}: reference {:.1} → {:.1} ({:+.1}), tolerance {:.1} → {:.1}",
                    before.reference,
                    cell.reference,
                    cell.reference - before.reference,
                    before.tolerance,
                    cell.tolerance
                );
            }
            Some(_) => {}
        }
    }
    for name in old.cells.keys().filter(|n| !new.cells.contains_key(*n)) {
        let _ = writeln!(out, "- {name}: removed (no config for it any more)");
    }
    if out.is_empty() {
        out.push_str("no reference changed\n");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(reference: f64, tolerance: f64) -> ExpectedCell {
        ExpectedCell {
            config: "x.json".into(),
            reference,
            tolerance,
            spread: None,
            seconds: None,
        }
    }

    #[test]
    fn tolerance_follows_the_spread_with_a_floor() {
        let spread = Spread::of(vec![0, 1, 2], vec![100.0, 110.0, 120.0]).unwrap();
        assert_eq!(spread.sample_std, 10.0);
        assert_eq!(spread.tolerance(200.0), 30.0);
        assert_eq!(spread.tolerance(1000.0), 100.0, "10% floor");
        assert!(Spread::of(vec![0], vec![1.0]).is_none());
        assert_eq!(cell(200.0, 30.0).floor(), 170.0);
    }

    #[test]
    fn the_diff_names_every_change() {
        let old = Expected {
            notes: vec![],
            tolerance_rule: String::new(),
            cells: [
                ("a/mlp".to_string(), cell(100.0, 10.0)),
                ("b/mlp".to_string(), cell(5.0, 1.0)),
            ]
            .into(),
        };
        let mut new = old.clone();
        new.cells.insert("a/mlp".into(), cell(90.0, 12.0));
        new.cells.remove("b/mlp");
        new.cells.insert("c/mlp".into(), cell(7.0, 1.0));
        let text = diff(&old, &new);
        assert!(
            text.contains("~ a/mlp: reference 100.0 → 90.0 (-10.0), tolerance 10.0 → 12.0"),
            "{text}"
        );
        assert!(text.contains("- b/mlp: removed"), "{text}");
        assert!(
            text.contains("+ c/mlp: reference 7.0, tolerance 1.0 (new cell)"),
            "{text}"
        );
        assert_eq!(diff(&old, &old), "no reference changed\n");
    }
}
