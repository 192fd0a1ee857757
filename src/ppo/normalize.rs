//! Running statistics for observation normalisation and reward scaling (gym's `NormalizeObservation` and
//! `NormalizeReward`, whose behaviour CleanRL's PPO results rely on). Kept in f64 and saved in checkpoints, so
//! evaluation and resumed runs use exactly the statistics training had.

use serde::{Deserialize, Serialize};

use crate::envs::{GroupKind, ObsGroups, ObsGroupsError};

/// Per-dimension running mean and variance, merged batch by batch (Chan et al.'s parallel update).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    /// Starts at a tiny positive count so the first batch does not divide by zero (gym's `epsilon`).
    pub count: f64,
}

impl RunningMeanStd {
    pub fn new(dim: usize) -> RunningMeanStd {
        RunningMeanStd {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Merges a batch of `rows` (row-major, `dim` columns).
    pub fn update(&mut self, rows: &[f64]) {
        let dim = self.dim();
        let n = (rows.len() / dim) as f64;
        if n == 0.0 {
            return;
        }
        let total = self.count + n;
        for d in 0..dim {
            let column = rows.iter().skip(d).step_by(dim);
            let batch_mean = column.clone().sum::<f64>() / n;
            let batch_var = column.map(|x| (x - batch_mean).powi(2)).sum::<f64>() / n;
            let delta = batch_mean - self.mean[d];
            let m2 =
                self.var[d] * self.count + batch_var * n + delta * delta * self.count * n / total;
            self.mean[d] += delta * n / total;
            self.var[d] = m2 / total;
        }
        self.count = total;
    }
}

/// Normalises observations with running statistics, then clips.
///
/// Without groups every coordinate has its own mean and variance (gym's `NormalizeObservation`). With
/// [`ObsGroups`] (from `EnvSpec::obs_groups`) statistics are pooled over each group's coordinates: `stats` then
/// has one entry per group, `Centered` groups keep a mean and variance, `Vector3` groups their second moment
/// E[x²] in `var` (their `mean` stays 0), `Raw` groups nothing. Counts are in rows: every row adds the same number
/// of values to a group, so weighting batches by rows gives the pooled statistics.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ObsNormalizer {
    pub stats: RunningMeanStd,
    pub clip: f64,
    /// When false, the statistics are not applied (observations are still clipped: coordinates to ± `clip`,
    /// `Vector3` groups in norm, `Raw` groups not at all).
    pub enabled: bool,
    /// Absent from checkpoints of ungrouped normalisers, which therefore read and write as before groups existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub groups: Option<ObsGroups>,
    /// Per-group batch sums, reused by every grouped update.
    #[serde(skip)]
    scratch: Vec<f64>,
}

/// Equal statistics and settings (the scratch buffer is not part of the state).
impl PartialEq for ObsNormalizer {
    fn eq(&self, other: &ObsNormalizer) -> bool {
        self.stats == other.stats
            && self.clip == other.clip
            && self.enabled == other.enabled
            && self.groups == other.groups
    }
}

const EPS: f64 = 1e-8;

impl ObsNormalizer {
    /// Per-coordinate statistics for `dim` coordinates.
    pub fn new(dim: usize, clip: f64, enabled: bool) -> ObsNormalizer {
        ObsNormalizer {
            stats: RunningMeanStd::new(dim),
            clip,
            enabled,
            groups: None,
            scratch: Vec::new(),
        }
    }

    /// Statistics pooled over `groups` (or per coordinate when `None`) for observations of `dim` coordinates.
    pub fn with_groups(
        dim: usize,
        groups: Option<&ObsGroups>,
        clip: f64,
        enabled: bool,
    ) -> Result<ObsNormalizer, ObsGroupsError> {
        let Some(groups) = groups else {
            return Ok(ObsNormalizer::new(dim, clip, enabled));
        };
        groups.check_dim(dim)?;
        Ok(ObsNormalizer {
            stats: RunningMeanStd::new(groups.num_groups()),
            clip,
            enabled,
            groups: Some(groups.clone()),
            scratch: vec![0.0; 3 * groups.num_groups()],
        })
    }

    /// Number of observation coordinates.
    pub fn dim(&self) -> usize {
        self.groups
            .as_ref()
            .map_or(self.stats.dim(), ObsGroups::dim)
    }

    /// Updates the statistics with a batch of raw observations (row-major), if enabled.
    pub fn update(&mut self, rows: &[f64]) {
        if !self.enabled {
            return;
        }
        match &self.groups {
            None => self.stats.update(rows),
            Some(groups) => update_grouped(&mut self.stats, groups, &mut self.scratch, rows),
        }
    }

    /// Writes the normalised rows into `out` (same shape) as f32, the policy's training type.
    pub fn normalize_into(&self, rows: &[f64], out: &mut [f32]) {
        if let Some(groups) = &self.groups {
            return self.normalize_grouped(groups, rows, out);
        }
        let dim = self.stats.dim();
        for (chunk, out) in rows.chunks(dim).zip(out.chunks_mut(dim)) {
            for d in 0..dim {
                let x = if self.enabled {
                    (chunk[d] - self.stats.mean[d]) / (self.stats.var[d] + EPS).sqrt()
                } else {
                    chunk[d]
                };
                out[d] = x.clamp(-self.clip, self.clip) as f32;
            }
        }
    }

    fn normalize_grouped(&self, groups: &ObsGroups, rows: &[f64], out: &mut [f32]) {
        let dim = groups.dim();
        let (mean, var) = (&self.stats.mean, &self.stats.var);
        for (row, out) in rows.chunks(dim).zip(out.chunks_mut(dim)) {
            let mut d = 0;
            while d < dim {
                let g = groups.group_of[d];
                match groups.kinds[g] {
                    GroupKind::Centered => {
                        let x = if self.enabled {
                            (row[d] - mean[g]) / (var[g] + EPS).sqrt()
                        } else {
                            row[d]
                        };
                        out[d] = x.clamp(-self.clip, self.clip) as f32;
                        d += 1;
                    }
                    GroupKind::Vector3 => {
                        let scale = if self.enabled {
                            1.0 / (var[g] + EPS).sqrt()
                        } else {
                            1.0
                        };
                        let v = [row[d] * scale, row[d + 1] * scale, row[d + 2] * scale];
                        let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                        let shrink = if norm > self.clip {
                            self.clip / norm
                        } else {
                            1.0
                        };
                        for k in 0..3 {
                            out[d + k] = (v[k] * shrink) as f32;
                        }
                        d += 3;
                    }
                    GroupKind::Raw => {
                        out[d] = row[d] as f32;
                        d += 1;
                    }
                }
            }
        }
    }
}

/// Merges a batch into pooled per-group statistics: two passes over the batch (group means, then squared
/// deviations for `Centered` or squares for `Vector3`), then Chan's update with counts in rows.
fn update_grouped(
    stats: &mut RunningMeanStd,
    groups: &ObsGroups,
    scratch: &mut Vec<f64>,
    rows: &[f64],
) {
    let (dim, num_groups) = (groups.dim(), groups.num_groups());
    let n = (rows.len() / dim) as f64;
    if n == 0.0 {
        return;
    }
    // Only a normaliser read from a checkpoint (scratch is not saved) resizes here, once.
    scratch.resize(3 * num_groups, 0.0);
    scratch.fill(0.0);
    let (sums, rest) = scratch.split_at_mut(num_groups);
    let (squares, values) = rest.split_at_mut(num_groups);
    for row in rows.chunks_exact(dim) {
        for (x, &g) in row.iter().zip(&groups.group_of) {
            sums[g] += x;
            values[g] += 1.0;
        }
    }
    for g in 0..num_groups {
        sums[g] /= values[g];
    }
    let means = &*sums;
    for row in rows.chunks_exact(dim) {
        for (x, &g) in row.iter().zip(&groups.group_of) {
            let centre = if groups.kinds[g] == GroupKind::Centered {
                means[g]
            } else {
                0.0
            };
            squares[g] += (x - centre) * (x - centre);
        }
    }
    let total = stats.count + n;
    for g in 0..num_groups {
        let batch = squares[g] / values[g];
        match groups.kinds[g] {
            GroupKind::Centered => {
                let delta = means[g] - stats.mean[g];
                let m2 = stats.var[g] * stats.count
                    + batch * n
                    + delta * delta * stats.count * n / total;
                stats.mean[g] += delta * n / total;
                stats.var[g] = m2 / total;
            }
            GroupKind::Vector3 => stats.var[g] = (stats.var[g] * stats.count + batch * n) / total,
            GroupKind::Raw => {}
        }
    }
    stats.count = total;
}

/// Scales rewards by the running standard deviation of each environment's discounted return, then clips.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardScaler {
    pub stats: RunningMeanStd,
    /// The discounted return of each environment's current episode.
    pub returns: Vec<f64>,
    pub gamma: f64,
    pub clip: f64,
    pub enabled: bool,
}

impl RewardScaler {
    pub fn new(num_envs: usize, gamma: f64, clip: f64, enabled: bool) -> RewardScaler {
        RewardScaler {
            stats: RunningMeanStd::new(1),
            returns: vec![0.0; num_envs],
            gamma,
            clip,
            enabled,
        }
    }

    /// Turns one step's raw rewards (one per environment) into training rewards, in place. `done[i]` ends
    /// environment i's episode after this step.
    pub fn scale(&mut self, rewards: &mut [f64], done: &[bool]) {
        if !self.enabled {
            return;
        }
        for (ret, &r) in self.returns.iter_mut().zip(rewards.iter()) {
            *ret = *ret * self.gamma + r;
        }
        self.stats.update(&self.returns);
        let std = (self.stats.var[0] + EPS).sqrt();
        for ((r, ret), &d) in rewards.iter_mut().zip(self.returns.iter_mut()).zip(done) {
            *r = (*r / std).clamp(-self.clip, self.clip);
            if d {
                *ret = 0.0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use GroupKind::{Centered, Raw, Vector3};

    /// Coordinates: [a, b | v.x v.y v.z | w.x w.y w.z | r]: a and b share a Centered group, v and w a Vector3 group.
    fn groups() -> ObsGroups {
        ObsGroups {
            kinds: vec![Centered, Vector3, Raw],
            group_of: vec![0, 0, 1, 1, 1, 1, 1, 1, 2],
        }
    }

    fn rows() -> Vec<f64> {
        vec![
            1.0, 3.0, 0.5, -1.0, 2.0, 0.0, 0.3, -0.2, 7.0, //
            -2.0, 4.0, 1.5, 0.4, -0.6, 2.5, -1.0, 0.1, -7.0, //
            0.5, 0.0, -0.3, 0.9, 1.1, 0.2, 0.0, -3.0, 100.0,
        ]
    }

    fn rotate_about_z(v: [f64; 3], angle: f64) -> [f64; 3] {
        let turn = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), angle);
        (turn * nalgebra::Vector3::from(v)).into()
    }

    /// Rotates every vector triple of `rows` (coordinates 2..8 of each row) about z.
    fn rotated(rows: &[f64], angle: f64) -> Vec<f64> {
        let mut out = rows.to_vec();
        for row in out.chunks_mut(9) {
            for start in [2, 5] {
                let v = rotate_about_z([row[start], row[start + 1], row[start + 2]], angle);
                row[start..start + 3].copy_from_slice(&v);
            }
        }
        out
    }

    #[test]
    fn centered_groups_pool_mean_and_variance_over_their_coordinates() {
        let mut norm = ObsNormalizer::with_groups(9, Some(&groups()), 10.0, true).unwrap();
        let all = rows();
        let (first, second) = all.split_at(18);
        norm.update(first);
        norm.update(second);
        // By hand: the six values of coordinates 0 and 1 over all rows, merged with the prior (mean 0, var 1,
        // count 1e-4 rows = 2e-4 values).
        let values: Vec<f64> = rows().chunks(9).flat_map(|r| [r[0], r[1]]).collect();
        let prior = 2e-4;
        let count = prior + values.len() as f64;
        let mean = values.iter().sum::<f64>() / count;
        let var = (prior * (1.0 + mean * mean)
            + values.iter().map(|x| (x - mean).powi(2)).sum::<f64>())
            / count;
        assert!(
            (norm.stats.mean[0] - mean).abs() < 1e-12,
            "{} vs {mean}",
            norm.stats.mean[0]
        );
        assert!(
            (norm.stats.var[0] - var).abs() < 1e-12,
            "{} vs {var}",
            norm.stats.var[0]
        );
        assert!((norm.stats.count - (1e-4 + 3.0)).abs() < 1e-15);
        // The second moment of the vector group: all 18 vector coordinates.
        let squares: Vec<f64> = rows()
            .chunks(9)
            .flat_map(|r| r[2..8].to_vec())
            .map(|x| x * x)
            .collect();
        let second_moment =
            (6e-4 * 1.0 + squares.iter().sum::<f64>()) / (6e-4 + squares.len() as f64);
        assert!((norm.stats.var[1] - second_moment).abs() < 1e-12);
        assert_eq!(norm.stats.mean[1], 0.0);

        let mut out = vec![0.0f32; 27];
        norm.normalize_into(&rows(), &mut out);
        let expected = ((rows()[0] - mean) / (var + EPS).sqrt()) as f32;
        assert_eq!(out[0], expected);
    }

    #[test]
    fn vector_normalisation_commutes_with_rotations_about_z() {
        let angle = 0.7;
        let mut plain = ObsNormalizer::with_groups(9, Some(&groups()), 10.0, true).unwrap();
        let mut turned = plain.clone();
        plain.update(&rows());
        turned.update(&rotated(&rows(), angle));
        // Rotations preserve squared norms, so the pooled second moment is the same.
        assert!((plain.stats.var[1] - turned.stats.var[1]).abs() < 1e-12);
        let (mut a, mut b) = (vec![0.0f32; 27], vec![0.0f32; 27]);
        plain.normalize_into(&rows(), &mut a);
        turned.normalize_into(&rotated(&rows(), angle), &mut b);
        let a_turned = rotated(&a.iter().map(|&x| x as f64).collect::<Vec<_>>(), angle);
        for (i, (x, y)) in a_turned.iter().zip(&b).enumerate() {
            assert!((x - *y as f64).abs() < 1e-5, "coordinate {i}: {x} vs {y}");
        }
        // Per-coordinate statistics would not commute: the x and y variances differ.
        let mut per_coordinate = ObsNormalizer::new(9, 10.0, true);
        per_coordinate.update(&rows());
        assert_ne!(per_coordinate.stats.var[2], per_coordinate.stats.var[3]);
    }

    #[test]
    fn vectors_are_clipped_in_norm_and_raw_groups_pass_unchanged() {
        let mut norm = ObsNormalizer::with_groups(9, Some(&groups()), 1.5, true).unwrap();
        norm.update(&rows());
        let mut out = vec![0.0f32; 27];
        norm.normalize_into(&rows(), &mut out);
        for row in out.chunks(9) {
            for start in [2, 5] {
                let norm = row[start..start + 3]
                    .iter()
                    .map(|x| (*x as f64).powi(2))
                    .sum::<f64>()
                    .sqrt();
                assert!(norm <= 1.5 + 1e-6, "{norm}");
            }
        }
        // A long vector keeps its direction.
        let row = &rows()[18..27];
        let scaled: Vec<f64> = row[5..8]
            .iter()
            .map(|x| x / (norm.stats.var[1] + EPS).sqrt())
            .collect();
        let length = scaled.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(length > 1.5);
        for k in 0..3 {
            assert!((out[18 + 5 + k] as f64 - scaled[k] * 1.5 / length).abs() < 1e-6);
        }
        assert_eq!([out[8], out[17], out[26]], [7.0, -7.0, 100.0]);
    }

    #[test]
    fn disabled_grouped_normaliser_only_clips() {
        let mut norm = ObsNormalizer::with_groups(9, Some(&groups()), 2.0, false).unwrap();
        norm.update(&rows());
        assert_eq!(norm.stats, RunningMeanStd::new(3));
        let mut out = vec![0.0f32; 27];
        norm.normalize_into(&rows(), &mut out);
        assert_eq!(out[1], 2.0); // 3.0 clipped
        assert_eq!(out[0], 1.0);
        assert_eq!(out[26], 100.0);
    }

    #[test]
    fn groups_must_fit_the_observation() {
        assert_eq!(
            ObsNormalizer::with_groups(8, Some(&groups()), 10.0, true).unwrap_err(),
            ObsGroupsError::Length {
                expected: 8,
                got: 9
            }
        );
        let broken = ObsGroups {
            kinds: vec![Vector3],
            group_of: vec![0, 0],
        };
        assert!(matches!(
            ObsNormalizer::with_groups(2, Some(&broken), 10.0, true),
            Err(ObsGroupsError::BrokenTriple {
                coordinate: 0,
                group: 0
            })
        ));
    }

    #[test]
    fn without_groups_the_normaliser_is_the_per_coordinate_one_and_saves_as_before() {
        let mut grouped_api = ObsNormalizer::with_groups(9, None, 10.0, true).unwrap();
        let mut plain = ObsNormalizer::new(9, 10.0, true);
        grouped_api.update(&rows());
        plain.update(&rows());
        assert_eq!(grouped_api, plain);
        let json = serde_json::to_value(&plain).unwrap();
        assert_eq!(
            json.as_object().unwrap().keys().collect::<Vec<_>>(),
            ["clip", "enabled", "stats"]
        );
        let back: ObsNormalizer = serde_json::from_value(json).unwrap();
        assert_eq!(back, plain);
    }

    #[test]
    fn a_grouped_normaliser_round_trips_through_json_and_keeps_updating_identically() {
        let mut norm = ObsNormalizer::with_groups(9, Some(&groups()), 10.0, true).unwrap();
        norm.update(&rows()[..18]);
        let mut back: ObsNormalizer =
            serde_json::from_str(&serde_json::to_string(&norm).unwrap()).unwrap();
        assert_eq!(back, norm);
        norm.update(&rows()[18..]);
        back.update(&rows()[18..]);
        assert_eq!(back, norm);
        assert_eq!(back.dim(), 9);
    }
}
