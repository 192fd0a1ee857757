//! Summary statistics shared by tables, sweeps, plots and the regression check; and the robust aggregates with
//! bootstrap confidence intervals that `table --stats` and `plot --profile` report (Agarwal et al., "Deep
//! Reinforcement Learning at the Edge of the Statistical Precipice", NeurIPS 2021, and their `rliable` library;
//! docs/statistics.md). Pure functions: the only state is the seeded random stream a [`Bootstrap`] hands out.

use std::cmp::Ordering;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Mean and population standard deviation (divided by n, as the paper's "mean ± std" rows); `None` when empty.
pub fn mean_std(values: &[f64]) -> Option<(f64, f64)> {
    if values.is_empty() {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let variance = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    Some((mean, variance.sqrt()))
}

/// Sample standard deviation (divided by n − 1), the estimate of seed-to-seed spread; `None` below two values.
pub fn sample_std(values: &[f64]) -> Option<f64> {
    if values.len() < 2 {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    Some((values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt())
}

/// The arithmetic mean; `None` when empty.
pub fn mean(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        None
    } else {
        Some(values.iter().sum::<f64>() / values.len() as f64)
    }
}

fn sorted(values: &[f64]) -> Vec<f64> {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted
}

/// The median (the mean of the two middle values for an even count, as numpy's); `None` when empty.
pub fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let sorted = sorted(values);
    let n = sorted.len();
    Some(if n % 2 == 1 {
        sorted[n / 2]
    } else {
        (sorted[n / 2 - 1] + sorted[n / 2]) / 2.0
    })
}

/// The trimmed mean as `scipy.stats.trim_mean(values, proportion)`: sorted, ⌊proportion · n⌋ values cut from each
/// end, the rest averaged. `None` when empty or when `proportion` is not in [0, 0.5) (scipy's "proportion too
/// big" is the case where nothing would be left, which for proportions below one half never happens).
pub fn trim_mean(values: &[f64], proportion: f64) -> Option<f64> {
    if values.is_empty() || !(0.0..0.5).contains(&proportion) {
        return None;
    }
    let sorted = sorted(values);
    let cut = (proportion * sorted.len() as f64).floor() as usize;
    mean(&sorted[cut..sorted.len() - cut])
}

/// The interquartile mean: the mean of the middle 50% of `values`, `scipy.stats.trim_mean(values, 0.25)` (for n
/// not divisible by 4, ⌊n/4⌋ values are cut from each end: n = 5 cuts one from each end and averages three).
pub fn iqm(values: &[f64]) -> Option<f64> {
    trim_mean(values, 0.25)
}

/// The probability of improvement P(A > B): the chance that a run drawn from `a` scores above one drawn from `b`,
/// ties counting one half. This is the Mann–Whitney U statistic of `a` over `n_a · n_b`, as `rliable`'s
/// `probability_of_improvement` on one task. `None` when either side is empty.
pub fn probability_of_improvement(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let b = sorted(b);
    // Twice U, an integer: each b below an a counts 2, each tie 1.
    let twice_u: usize = a
        .iter()
        .map(|x| {
            let below = b.partition_point(|y| y.total_cmp(x) == Ordering::Less);
            let not_above = b.partition_point(|y| y.total_cmp(x) != Ordering::Greater);
            2 * below + (not_above - below)
        })
        .sum();
    Some(twice_u as f64 / (2 * a.len() * b.len()) as f64)
}

/// The fraction of `values` strictly above `tau` (a point of a performance profile, `rliable`'s score
/// distribution `mean(scores > tau)`); 0 when empty.
pub fn fraction_above(values: &[f64], tau: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.iter().filter(|v| **v > tau).count() as f64 / values.len() as f64
}

/// The performance profile of `values` at each of `taus`: the fraction of runs scoring above τ.
pub fn performance_profile(values: &[f64], taus: &[f64]) -> Vec<f64> {
    let sorted = sorted(values);
    taus.iter()
        .map(|tau| {
            if sorted.is_empty() {
                return 0.0;
            }
            let not_above = sorted.partition_point(|v| v <= tau);
            (sorted.len() - not_above) as f64 / sorted.len() as f64
        })
        .collect()
}

/// The `q` quantile (0 ≤ q ≤ 1) of ascending `sorted` values by linear interpolation between order statistics
/// (numpy's default, R's type 7). `None` when empty.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() || !(0.0..=1.0).contains(&q) {
        return None;
    }
    let h = (sorted.len() - 1) as f64 * q;
    let below = h.floor() as usize;
    let above = (below + 1).min(sorted.len() - 1);
    Some(sorted[below] + (h - below as f64) * (sorted[above] - sorted[below]))
}

/// A confidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub low: f64,
    pub high: f64,
}

impl Interval {
    pub fn contains(&self, value: f64) -> bool {
        self.low <= value && value <= self.high
    }
}

/// Why a [`Bootstrap`] cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BootstrapError {
    #[error(
        "{resamples} bootstrap resamples: a {percent:.0}% percentile interval needs at least {min} (the default is \
         {default})",
        percent = CONFIDENCE * 100.0,
        min = Bootstrap::MIN_RESAMPLES,
        default = Bootstrap::DEFAULT_RESAMPLES
    )]
    TooFewResamples { resamples: usize },
}

/// The confidence level of every interval: 95%.
pub const CONFIDENCE: f64 = 0.95;

/// Settings of the percentile bootstrap: how many resamples, and the seed that makes the intervals reproducible.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bootstrap {
    resamples: usize,
    seed: u64,
}

impl Bootstrap {
    pub const DEFAULT_RESAMPLES: usize = 10_000;
    /// Fewer resamples leave the 2.5% and 97.5% quantiles resting on one or two resampled values.
    pub const MIN_RESAMPLES: usize = 100;
    pub const DEFAULT_SEED: u64 = 0;

    pub fn new(resamples: usize, seed: u64) -> Result<Bootstrap, BootstrapError> {
        if resamples < Self::MIN_RESAMPLES {
            return Err(BootstrapError::TooFewResamples { resamples });
        }
        Ok(Bootstrap { resamples, seed })
    }

    pub fn resamples(&self) -> usize {
        self.resamples
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The random stream for the interval named `key` (e.g. `iqm/hopper/CoordiGraph`): the seed picks the
    /// generator, the key its stream, so an interval does not change when other cells are added to a table.
    pub fn rng(&self, key: &str) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(fnv1a(key.as_bytes()));
        rng
    }

    /// Percentile intervals of each component of `statistic` over the stratified bootstrap: each resample draws
    /// each of `groups` with replacement to its own size, independently of the others (runs resampled within
    /// each agent, and each model's runs on their own), and `statistic` maps the resampled groups to as many
    /// values as it returns for the original groups.
    pub fn intervals<F>(&self, groups: &[&[f64]], key: &str, mut statistic: F) -> Vec<Interval>
    where
        F: FnMut(&[Vec<f64>]) -> Vec<f64>,
    {
        let mut rng = self.rng(key);
        let mut resampled: Vec<Vec<f64>> = groups.iter().map(|g| g.to_vec()).collect();
        let width = statistic(&resampled).len();
        let mut draws: Vec<Vec<f64>> = vec![Vec::with_capacity(self.resamples); width];
        for _ in 0..self.resamples {
            for (group, sample) in groups.iter().zip(&mut resampled) {
                for value in sample.iter_mut() {
                    *value = group[rng.random_range(0..group.len())];
                }
            }
            for (column, value) in draws.iter_mut().zip(statistic(&resampled)) {
                column.push(value);
            }
        }
        let tail = (1.0 - CONFIDENCE) / 2.0;
        draws
            .into_iter()
            .map(|mut column| {
                column.sort_by(f64::total_cmp);
                Interval {
                    low: quantile_sorted(&column, tail).unwrap_or(f64::NAN),
                    high: quantile_sorted(&column, 1.0 - tail).unwrap_or(f64::NAN),
                }
            })
            .collect()
    }

    /// As [`Bootstrap::intervals`] for a statistic of one value.
    pub fn interval<F>(&self, groups: &[&[f64]], key: &str, mut statistic: F) -> Interval
    where
        F: FnMut(&[Vec<f64>]) -> f64,
    {
        self.intervals(groups, key, |g| vec![statistic(g)])[0]
    }
}

impl Default for Bootstrap {
    fn default() -> Bootstrap {
        Bootstrap {
            resamples: Self::DEFAULT_RESAMPLES,
            seed: Self::DEFAULT_SEED,
        }
    }
}

/// 64-bit FNV-1a: a hash that stays the same across platforms and Rust versions (std's does not promise to).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |hash, byte| {
        (hash ^ u64::from(*byte)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The IQM of all runs of all groups pooled (`rliable`'s `aggregate_iqm` on a runs × tasks matrix).
pub fn pooled_iqm(groups: &[Vec<f64>]) -> Option<f64> {
    iqm(&groups.concat())
}

/// P(A > B) averaged over tasks, from groups laid out `[a_1, b_1, a_2, b_2, …]` (`rliable`'s
/// `probability_of_improvement` on two runs × tasks matrices). `None` when there is no pair or a side is empty.
pub fn mean_probability_of_improvement(pairs: &[Vec<f64>]) -> Option<f64> {
    if pairs.is_empty() || pairs.len() % 2 != 0 {
        return None;
    }
    let ps: Option<Vec<f64>> = pairs
        .chunks(2)
        .map(|pair| probability_of_improvement(&pair[0], &pair[1]))
        .collect();
    mean(&ps?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, StandardNormal};

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn population_and_sample_spread() {
        assert_eq!(mean_std(&[]), None);
        assert_eq!(mean_std(&[3.0]), Some((3.0, 0.0)));
        let (mean, std) = mean_std(&[1.0, 3.0]).unwrap();
        assert_eq!((mean, std), (2.0, 1.0));
        assert_eq!(sample_std(&[1.0]), None);
        assert!((sample_std(&[1.0, 3.0]).unwrap() - 2f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn stats_median_of_odd_and_even_counts() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[7.0]), Some(7.0));
        assert_eq!(median(&[9.0, 1.0, 4.0]), Some(4.0));
        assert_eq!(median(&[9.0, 1.0, 4.0, 2.0]), Some(3.0));
    }

    #[test]
    fn stats_iqm_by_hand_for_four_five_and_eight_runs() {
        // n = 4: ⌊4/4⌋ = 1 cut from each end of 1 2 3 10 → (2 + 3) / 2.
        assert_eq!(iqm(&[10.0, 1.0, 3.0, 2.0]), Some(2.5));
        // n = 5: ⌊5/4⌋ = 1 cut from each end of 1 2 3 4 100 → (2 + 3 + 4) / 3 (not the 2.5 middle values).
        assert_eq!(iqm(&[100.0, 4.0, 1.0, 3.0, 2.0]), Some(3.0));
        // n = 8 with ties: 0 1 | 2 2 2 5 | 9 9 → (2 + 2 + 2 + 5) / 4.
        assert_eq!(
            iqm(&[9.0, 2.0, 0.0, 5.0, 2.0, 9.0, 1.0, 2.0]),
            Some(11.0 / 4.0)
        );
        // Below four runs nothing is cut: the IQM is the mean.
        assert_eq!(iqm(&[1.0, 2.0, 6.0]), Some(3.0));
        assert_eq!(iqm(&[5.0]), Some(5.0));
        assert_eq!(iqm(&[]), None);
        // n = 7: ⌊7/4⌋ = 1 from each end, five averaged.
        assert!(close(
            iqm(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 60.0]).unwrap(),
            3.0
        ));
        assert_eq!(trim_mean(&[1.0, 2.0], 0.5), None);
        assert_eq!(trim_mean(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.0), Some(3.0));
    }

    #[test]
    fn stats_probability_of_improvement_by_hand_with_ties() {
        // n = 4 against 4: a = 1 3 5 7, b = 2 3 4 8. Pairs with a > b: 1→0, 3→1 (2), 5→3 (2 3 4), 7→3; ties: 3=3.
        // U = 7 + 0.5 = 7.5 of 16.
        let a = [7.0, 1.0, 5.0, 3.0];
        let b = [3.0, 8.0, 2.0, 4.0];
        assert_eq!(probability_of_improvement(&a, &b), Some(7.5 / 16.0));
        assert_eq!(probability_of_improvement(&b, &a), Some(8.5 / 16.0));
        // n = 5 against 5, all tied: one half, as rliable's special case for equal score arrays.
        let same = [2.0, 2.0, 2.0, 2.0, 2.0];
        assert_eq!(probability_of_improvement(&same, &same), Some(0.5));
        // n = 5 against 8: a = 0 1 1 4 9, b = 1 1 1 2 3 4 4 10.
        // a=0: 0; a=1: 0 above, 3 ties → 1.5; twice; a=4: 5 above (1 1 1 2 3), 2 ties → 6; a=9: 7 above → 7.
        // U = 0 + 1.5 + 1.5 + 6 + 7 = 16 of 40.
        let a = [4.0, 1.0, 9.0, 0.0, 1.0];
        let b = [1.0, 4.0, 1.0, 10.0, 2.0, 1.0, 3.0, 4.0];
        assert_eq!(probability_of_improvement(&a, &b), Some(16.0 / 40.0));
        // P(A > B) + P(B > A) = 1 always.
        assert_eq!(probability_of_improvement(&b, &a), Some(24.0 / 40.0));
        assert_eq!(probability_of_improvement(&a, &[]), None);
        // Averaged over two tasks: (16/40 + 7.5/16) / 2.
        let pairs = vec![
            a.to_vec(),
            b.to_vec(),
            vec![7.0, 1.0, 5.0, 3.0],
            vec![3.0, 8.0, 2.0, 4.0],
        ];
        assert!(close(
            mean_probability_of_improvement(&pairs).unwrap(),
            (0.4 + 7.5 / 16.0) / 2.0
        ));
        assert_eq!(mean_probability_of_improvement(&pairs[..3]), None);
    }

    #[test]
    fn stats_profiles_count_runs_strictly_above_tau() {
        let values = [0.5, 1.0, 1.0, 2.0];
        assert_eq!(
            performance_profile(&values, &[0.0, 0.5, 1.0, 1.5, 2.0]),
            [1.0, 0.75, 0.25, 0.25, 0.0]
        );
        for tau in [0.0, 0.5, 1.0, 1.5, 2.0] {
            assert_eq!(
                fraction_above(&values, tau),
                performance_profile(&values, &[tau])[0]
            );
        }
        assert_eq!(performance_profile(&[], &[1.0]), [0.0]);
    }

    #[test]
    fn stats_quantiles_interpolate_like_numpy() {
        let sorted = [1.0, 2.0, 4.0, 8.0];
        assert_eq!(quantile_sorted(&sorted, 0.0), Some(1.0));
        assert_eq!(quantile_sorted(&sorted, 1.0), Some(8.0));
        // numpy.percentile([1, 2, 4, 8], 50) = 3; 25 → 1.75; 97.5 → 7.7.
        assert_eq!(quantile_sorted(&sorted, 0.5), Some(3.0));
        assert_eq!(quantile_sorted(&sorted, 0.25), Some(1.75));
        assert!(close(quantile_sorted(&sorted, 0.975).unwrap(), 7.7));
        assert_eq!(quantile_sorted(&[], 0.5), None);
    }

    #[test]
    fn stats_bootstrap_needs_enough_resamples_and_is_reproducible() {
        let error = Bootstrap::new(0, 1).unwrap_err().to_string();
        assert!(
            error.contains("0 bootstrap resamples") && error.contains("at least 100"),
            "{error}"
        );
        let bootstrap = Bootstrap::new(500, 7).unwrap();
        let runs = [1.0, 5.0, 2.0, 8.0, 3.0];
        let ci = |b: &Bootstrap, key: &str| b.interval(&[&runs[..]], key, |g| iqm(&g[0]).unwrap());
        let first = ci(&bootstrap, "iqm/hopper/MLP");
        assert_eq!(first, ci(&bootstrap, "iqm/hopper/MLP"));
        assert_ne!(first, ci(&bootstrap, "iqm/walker2d/MLP"));
        assert_ne!(
            first,
            ci(&Bootstrap::new(500, 8).unwrap(), "iqm/hopper/MLP")
        );
        assert!(first.low <= iqm(&runs).unwrap() && iqm(&runs).unwrap() <= first.high);
        assert!(first.low >= 1.0 && first.high <= 8.0, "{first:?}");
        // A constant sample has a point interval.
        let flat = bootstrap.interval(&[&[4.0, 4.0, 4.0][..]], "flat", |g| mean(&g[0]).unwrap());
        assert_eq!(
            flat,
            Interval {
                low: 4.0,
                high: 4.0
            }
        );
    }

    #[test]
    fn stats_stratified_resampling_keeps_each_group_apart() {
        // Group one is all 0, group two all 10: every resample keeps three 0s and two 10s, so the pooled mean is
        // always 4 (an unstratified resample of the pooled five would vary).
        let bootstrap = Bootstrap::new(200, 3).unwrap();
        let zeros = [0.0, 0.0, 0.0];
        let tens = [10.0, 10.0];
        let ci = bootstrap.interval(&[&zeros[..], &tens[..]], "strata", |g| {
            mean(&g.concat()).unwrap()
        });
        assert_eq!(
            ci,
            Interval {
                low: 4.0,
                high: 4.0
            }
        );
        // P(A > B) with A entirely above B on one task and tied with it on another: always (1 + 0.5) / 2.
        let ci = bootstrap.interval(
            &[&[5.0, 6.0][..], &[1.0, 2.0, 3.0], &[1.0, 1.0], &[1.0]],
            "pairs",
            |g| mean_probability_of_improvement(g).unwrap(),
        );
        assert_eq!(
            ci,
            Interval {
                low: 0.75,
                high: 0.75
            }
        );
    }

    /// The percentile interval of the mean of 50 standard-normal values covers the true mean (0) about 95% of the
    /// time. Seeded, so the count is fixed; the window is wide enough for the percentile method's slight
    /// under-coverage at n = 50 and the sampling error of 400 repeats (±1.1%).
    #[test]
    fn stats_bootstrap_interval_covers_the_mean_of_normal_samples() {
        let repeats = 400;
        let bootstrap = Bootstrap::new(1_000, 11).unwrap();
        let mut data_rng = ChaCha8Rng::seed_from_u64(2021);
        let mut covered = 0;
        for repeat in 0..repeats {
            let sample: Vec<f64> = (0..50)
                .map(|_| StandardNormal.sample(&mut data_rng))
                .collect();
            let ci = bootstrap.interval(&[sample.as_slice()], &format!("coverage/{repeat}"), |g| {
                mean(&g[0]).unwrap()
            });
            assert!(ci.low < ci.high);
            covered += usize::from(ci.contains(0.0));
        }
        let coverage = covered as f64 / repeats as f64;
        assert!(
            (0.92..=0.97).contains(&coverage),
            "coverage {coverage} of {repeats} intervals"
        );
    }
}
