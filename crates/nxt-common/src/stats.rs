//! Small statistics shared by the run's timing summary, the report and the benchmarks:
//! nearest-rank percentiles, medians, histograms and the Wilson interval of a rate.

/// Percentile (0–100) of a sorted sample, nearest-rank; `None` when empty.
pub fn percentile<T: Copy>(sorted: &[T], p: f64) -> Option<T> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

/// The 95 % Wilson score interval of `successes` in `n` trials, as (low, high) rates; (0, 1)
/// for no trials. Unlike the normal approximation it stays inside [0, 1] and is honest at
/// 0 and n successes.
pub fn wilson(successes: u64, n: u64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (k, n) = (successes as f64, n as f64);
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Nearest-rank percentile (0–100) of unsorted numbers; `None` when empty.
pub fn percentile_of(values: &[u64], p: f64) -> Option<u64> {
    let mut v = values.to_vec();
    v.sort_unstable();
    percentile(&v, p)
}

/// Which bucket a value equal to a bucket's upper bound falls in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bound {
    /// Bucket `i` holds `upper[i - 1] < v <= upper[i]` ("≤ 2 ms").
    Inclusive,
    /// Bucket `i` holds `upper[i - 1] <= v < upper[i]` (bins `[i·w, (i+1)·w)`).
    Exclusive,
}

/// Counts of `values` per bucket, bucket `i` ending at `upper[i]` (ascending). The first
/// bucket also takes everything below it (and NaN), the last everything above it, so every
/// value is counted once.
pub fn histogram(values: impl IntoIterator<Item = f64>, upper: &[f64], bound: Bound) -> Vec<usize> {
    let mut counts = vec![0; upper.len()];
    let Some(last) = upper.len().checked_sub(1) else {
        return counts;
    };
    for v in values {
        let i = match bound {
            Bound::Inclusive => upper.partition_point(|&b| b < v),
            Bound::Exclusive => upper.partition_point(|&b| b <= v),
        };
        counts[i.min(last)] += 1;
    }
    counts
}

/// The median of numbers (the mean of the two middle ones for an even count); NaN when empty.
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn wilson_matches_the_textbook_values() {
        // 49 of 50: 0.895 .. 0.996; 48 of 50: 0.865 .. 0.989.
        let (lo, hi) = wilson(49, 50);
        assert!(
            (lo - 0.8950).abs() < 5e-4 && (hi - 0.9965).abs() < 5e-4,
            "{lo} {hi}"
        );
        let (lo, _) = wilson(48, 50);
        assert!((lo - 0.8654).abs() < 5e-4, "{lo}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
        let (lo, hi) = wilson(20, 20);
        assert!(lo > 0.83 && hi == 1.0, "{lo} {hi}");
    }

    #[test]
    fn percentile_of_unsorted_numbers() {
        assert_eq!(percentile_of(&[5, 1, 3], 50.0), Some(3));
        assert_eq!(
            percentile_of(&[5, 1, 3, 9, 7, 2, 4, 8, 6, 10], 90.0),
            Some(9)
        );
        assert_eq!(percentile_of(&[], 50.0), None);
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(Vec::new()).is_nan());
    }

    #[test]
    fn histogram_puts_a_bound_on_the_side_asked_for() {
        let v = [0.5, 1.0, 1.5, 2.0, 9.0, -1.0];
        assert_eq!(
            histogram(v, &[1.0, 2.0, 4.0], Bound::Inclusive),
            vec![3, 2, 1]
        );
        assert_eq!(
            histogram(v, &[1.0, 2.0, 4.0], Bound::Exclusive),
            vec![2, 2, 2]
        );
        assert_eq!(
            histogram([f64::NAN], &[1.0, 2.0], Bound::Exclusive),
            vec![1, 0]
        );
        assert!(histogram(v, &[], Bound::Inclusive).is_empty());
    }

    #[test]
    fn percentile_nearest_rank() {
        let v: Vec<Duration> = (1..=100).map(Duration::from_millis).collect();
        assert_eq!(percentile(&v, 50.0), Some(Duration::from_millis(50)));
        let ms: Vec<f64> = (1..=200).map(f64::from).collect();
        assert_eq!(
            percentile(&ms, 99.0),
            Some(198.0),
            "the same rank for any sorted sample"
        );
        assert_eq!(percentile(&v, 95.0), Some(Duration::from_millis(95)));
        assert_eq!(percentile(&v, 100.0), Some(Duration::from_millis(100)));
        assert_eq!(percentile::<Duration>(&[], 50.0), None);
    }
}
