//! Small statistics: mean, standard error, Wilson intervals.

/// Mean of a non-empty slice (NaN when empty).
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Standard error of the mean: sample std (n - 1) / sqrt(n); 0 for fewer than 2 values.
pub fn std_error(x: &[f64]) -> f64 {
    let n = x.len();
    if n < 2 {
        return 0.0;
    }
    let m = mean(x);
    let var = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64;
    (var / n as f64).sqrt()
}

/// The 95 % Wilson score interval of `k` successes in `n` trials (z = 1.959964).
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_a_hand_computed_case() {
        // 18 of 20: p = 0.9; centre = (0.9 + 3.8415/40) / (1 + 3.8415/20) = 0.83546;
        // half = 1.96 sqrt(0.0045 + 3.8415/1600) / 1.19207 = 0.13658.
        let (lo, hi) = wilson(18, 20);
        assert!(
            (lo - 0.6990).abs() < 1e-3 && (hi - 0.9721).abs() < 1e-3,
            "{lo} {hi}"
        );
        assert_eq!(wilson(0, 0), (0.0, 1.0));
        let (lo, hi) = wilson(20, 20);
        assert!(hi == 1.0 && lo > 0.8);
    }

    #[test]
    fn standard_error_by_hand() {
        // (1, 2, 3, 4): mean 2.5, sample var 5/3, SE sqrt(5/12).
        assert!((std_error(&[1.0, 2.0, 3.0, 4.0]) - (5.0f64 / 12.0).sqrt()).abs() < 1e-15);
        assert_eq!(std_error(&[3.0]), 0.0);
    }
}
