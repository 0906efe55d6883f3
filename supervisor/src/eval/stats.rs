//! The statistics of `firefleet eval`: pure functions of the numbers, no I/O, no clock.
//!
//! * **Quantiles** are linear interpolations between order statistics (Hyndman & Fan's type 7,
//!   what numpy and R use by default); the median is the 0.5 quantile (the mean of the two
//!   middle values for an even count).
//! * **The median's confidence interval** is the exact, distribution-free order-statistic
//!   interval: with x₍₁₎ ≤ … ≤ x₍ₙ₎, the interval [x₍ₖ₎, x₍ₙ₊₁₋ₖ₎] holds the true median with
//!   probability 1 − 2·P(B ≤ k − 1), B ~ Binomial(n, ½), whatever the distribution (continuous).
//!   The largest k whose coverage is still at least the level is used, so the interval is as
//!   short as the level allows, and its actual coverage is reported beside it. It needs no
//!   random numbers: the same runs always give the same interval. Below six runs no pair of
//!   order statistics reaches 95 % (n = 5: [min, max] covers 93.75 %); then [min, max] is given
//!   with its lower coverage.
//! * **The paired comparison** of two controllers over the same seeds is the ratio of their
//!   medians, with a percentile interval from a paired bootstrap: seeds are resampled with
//!   replacement (the pair of runs of one seed stays together, so the seed's difficulty
//!   cancels) [`BOOTSTRAP_RESAMPLES`] times, with a SplitMix64 stream of a fixed seed
//!   ([`BOOTSTRAP_SEED`]): deterministic too.

use firefleet_common::rng::SplitMix64;

/// Resamples of the paired bootstrap.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;
/// The bootstrap's generator seed (fixed: the same results give the same interval).
pub const BOOTSTRAP_SEED: u64 = 12;

/// The `q` quantile (0 ≤ q ≤ 1) of `xs` by linear interpolation (type 7); `None` if empty.
pub fn quantile(xs: &[f64], q: f64) -> Option<f64> {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    quantile_sorted(&v, q)
}

fn quantile_sorted(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let h = (v.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(v.len() - 1);
    Some(v[lo] + (h - lo as f64) * (v[hi] - v[lo]))
}

pub fn median(xs: &[f64]) -> Option<f64> {
    quantile(xs, 0.5)
}

pub fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// P(B ≤ k) for B ~ Binomial(n, ½), summed in log space (no overflow for any n).
pub fn binomial_half_cdf(n: usize, k: usize) -> f64 {
    if k >= n {
        return 1.0;
    }
    let ln_half_n = -(n as f64) * std::f64::consts::LN_2;
    let mut ln_c = 0.0; // ln C(n, 0)
    let mut sum = 0.0;
    for j in 0..=k {
        if j > 0 {
            ln_c += ((n - j + 1) as f64).ln() - (j as f64).ln();
        }
        sum += (ln_c + ln_half_n).exp();
    }
    sum.min(1.0)
}

/// A confidence interval and the probability it actually has of holding the true value.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
    pub coverage: f64,
}

/// The exact order-statistic interval for the median at `level` (e.g. 0.95); see the module
/// documentation. `None` if `xs` is empty.
pub fn median_ci(xs: &[f64], level: f64) -> Option<Interval> {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return None;
    }
    // coverage(k) = 1 − 2·P(B ≤ k − 1) falls as k grows; take the largest k ≤ n/2 meeting the
    // level, else k = 1 ([min, max]).
    let coverage = |k: usize| 1.0 - 2.0 * binomial_half_cdf(n, k - 1);
    let mut k = 1;
    while k < n.div_ceil(2) && coverage(k + 1) >= level {
        k += 1;
    }
    let cov = if n == 1 { 0.0 } else { coverage(k) };
    Some(Interval {
        lo: v[k - 1],
        hi: v[n - k],
        coverage: cov,
    })
}

/// The ratio of medians `median(new) / median(base)` of paired samples, and its paired
/// bootstrap percentile interval at `level`. `None` with no pairs, or a base median of 0.
pub fn paired_ratio_of_medians(
    base: &[f64],
    new: &[f64],
    level: f64,
    resamples: usize,
    seed: u64,
) -> Option<(f64, Interval)> {
    assert_eq!(base.len(), new.len(), "paired samples");
    let n = base.len();
    let ratio = |b: f64, x: f64| (b != 0.0).then(|| x / b);
    let r = ratio(median(base)?, median(new)?)?;
    let mut rng = SplitMix64::new(seed);
    let mut rs: Vec<f64> = Vec::with_capacity(resamples);
    let (mut bs, mut ns) = (vec![0.0; n], vec![0.0; n]);
    for _ in 0..resamples {
        for j in 0..n {
            let i = rng.below(n as u64) as usize;
            bs[j] = base[i];
            ns[j] = new[i];
        }
        bs.sort_by(f64::total_cmp);
        ns.sort_by(f64::total_cmp);
        // A resample whose base median is 0 has no ratio: it is left out.
        if let Some(x) = ratio(
            quantile_sorted(&bs, 0.5).unwrap(),
            quantile_sorted(&ns, 0.5).unwrap(),
        ) {
            rs.push(x);
        }
    }
    rs.sort_by(f64::total_cmp);
    let a = (1.0 - level) / 2.0;
    Some((
        r,
        Interval {
            lo: quantile_sorted(&rs, a)?,
            hi: quantile_sorted(&rs, 1.0 - a)?,
            coverage: level,
        },
    ))
}

/// What `summary.json` says of one metric of one group.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Stats {
    pub n: usize,
    pub median: f64,
    pub p90: f64,
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    /// The median's exact order-statistic interval, `[lo, hi]`.
    pub ci95: [f64; 2],
    /// The probability that interval has of holding the median (≥ 0.95 from six runs on).
    pub ci95_coverage: f64,
}

/// The statistics of `xs` (non-finite values left out); `None` if nothing is left.
pub fn stats(xs: &[f64]) -> Option<Stats> {
    let v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    let ci = median_ci(&v, 0.95)?;
    Some(Stats {
        n: v.len(),
        median: median(&v)?,
        p90: quantile(&v, 0.9)?,
        mean: mean(&v)?,
        min: quantile(&v, 0.0)?,
        max: quantile(&v, 1.0)?,
        ci95: [ci.lo, ci.hi],
        ci95_coverage: ci.coverage,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_like_numpy() {
        let xs = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0];
        assert_eq!(median(&xs), Some(3.5));
        // numpy.percentile([3,1,4,1,5,9,2,6], 90) = 6.9
        assert!((quantile(&xs, 0.9).unwrap() - 6.9).abs() < 1e-12);
        assert_eq!(quantile(&xs, 0.0), Some(1.0));
        assert_eq!(quantile(&xs, 1.0), Some(9.0));
        assert_eq!(median(&[7.0]), Some(7.0));
        assert_eq!(median(&[]), None);
        assert_eq!(mean(&[1.0, 2.0, 6.0]), Some(3.0));
    }

    #[test]
    fn binomial_cdf_matches_exact_fractions() {
        // P(B ≤ 1), n = 10: (1 + 10)/1024.
        assert!((binomial_half_cdf(10, 1) - 11.0 / 1024.0).abs() < 1e-15);
        // P(B ≤ 5), n = 10: 638/1024.
        assert!((binomial_half_cdf(10, 5) - 638.0 / 1024.0).abs() < 1e-14);
        assert_eq!(binomial_half_cdf(4, 4), 1.0);
        // Large n does not overflow: P(B ≤ n/2) is a little above ½.
        let p = binomial_half_cdf(10_000, 5_000);
        assert!(p > 0.5 && p < 0.51, "{p}");
    }

    #[test]
    fn the_median_interval_is_the_known_order_statistics() {
        let xs: Vec<f64> = (1..=10).map(f64::from).collect();
        // n = 10: [x(2), x(9)] covers 1 − 2·11/1024 = 97.85 %; [x(3), x(8)] only 89.1 %.
        let ci = median_ci(&xs, 0.95).unwrap();
        assert_eq!((ci.lo, ci.hi), (2.0, 9.0));
        assert!((ci.coverage - (1.0 - 22.0 / 1024.0)).abs() < 1e-12);
        // n = 20: [x(6), x(15)] (coverage 95.86 %).
        let xs: Vec<f64> = (1..=20).map(f64::from).collect();
        let ci = median_ci(&xs, 0.95).unwrap();
        assert_eq!((ci.lo, ci.hi), (6.0, 15.0));
        assert!(ci.coverage >= 0.95 && ci.coverage < 0.96, "{ci:?}");
        // n = 4: no pair reaches 95 %; [min, max] with its coverage 87.5 %.
        let ci = median_ci(&[4.0, 1.0, 3.0, 2.0], 0.95).unwrap();
        assert_eq!((ci.lo, ci.hi, ci.coverage), (1.0, 4.0, 0.875));
        assert_eq!(median_ci(&[], 0.95), None);
    }

    #[test]
    fn the_median_interval_covers_the_true_median_at_least_95_percent() {
        // Exponential samples (true median ln 2), 4000 trials each of n = 8, 12, 30.
        let mut rng = SplitMix64::new(2024);
        for n in [8usize, 12, 30] {
            let trials = 4000;
            let mut hits = 0;
            let mut nominal = 0.0;
            for _ in 0..trials {
                let xs: Vec<f64> = (0..n).map(|_| -(1.0 - rng.next_f64()).ln()).collect();
                let ci = median_ci(&xs, 0.95).unwrap();
                nominal = ci.coverage;
                hits +=
                    (ci.lo <= std::f64::consts::LN_2 && std::f64::consts::LN_2 <= ci.hi) as usize;
            }
            let seen = hits as f64 / trials as f64;
            // The coverage is exact: what is seen is the nominal value within sampling error.
            let se = (nominal * (1.0 - nominal) / trials as f64).sqrt();
            assert!(nominal >= 0.95, "n = {n}: nominal {nominal}");
            assert!(
                (seen - nominal).abs() < 4.0 * se,
                "n = {n}: seen {seen}, nominal {nominal}"
            );
        }
    }

    #[test]
    fn the_paired_bootstrap_is_deterministic_and_exact_on_scaled_pairs() {
        let base = [310.0, 120.0, 800.0, 95.0, 400.0, 233.0, 610.0, 150.0];
        let half: Vec<f64> = base.iter().map(|x| x * 0.5).collect();
        let (r, ci) =
            paired_ratio_of_medians(&base, &half, 0.95, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED)
                .unwrap();
        // Every resample keeps the pairs together, so every resampled ratio is exactly ½.
        assert_eq!((r, ci.lo, ci.hi), (0.5, 0.5, 0.5));
        let noisy: Vec<f64> = base
            .iter()
            .enumerate()
            .map(|(i, x)| x * (0.6 + 0.05 * (i % 3) as f64))
            .collect();
        let a = paired_ratio_of_medians(&base, &noisy, 0.95, 2000, 7).unwrap();
        let b = paired_ratio_of_medians(&base, &noisy, 0.95, 2000, 7).unwrap();
        assert_eq!(a, b, "same seed, same interval");
        assert!(a.1.lo >= 0.6 - 1e-12 && a.1.hi <= 0.7 + 1e-12, "{a:?}");
        assert!(a.1.lo <= a.0 && a.0 <= a.1.hi, "{a:?}");
        assert_eq!(paired_ratio_of_medians(&[], &[], 0.95, 10, 1), None);
        assert_eq!(
            paired_ratio_of_medians(&[0.0, 0.0], &[1.0, 2.0], 0.95, 10, 1),
            None
        );
    }

    #[test]
    fn stats_leave_out_what_is_not_a_number() {
        let s = stats(&[1.0, f64::NAN, 3.0, 2.0]).unwrap();
        assert_eq!((s.n, s.median, s.min, s.max), (3, 2.0, 1.0, 3.0));
        assert_eq!(stats(&[f64::INFINITY]), None);
    }
}
