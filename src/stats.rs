//! The one definition of the summary statistics every table, report and
//! figure uses, so that a median read in a table and drawn in a figure of
//! the same run is the same number.
//!
//! Quantiles interpolate linearly between order statistics (the definition
//! NumPy and R use by default): the q-quantile of sorted x_0..x_{n-1} is
//! x_k + (x_{k+1} - x_k) (r - k) with r = q (n - 1) and k = floor(r).

/// The q-quantile of `values` (NaN ones are left out; NaN if none is left).
pub fn quantile(values: impl IntoIterator<Item = f64>, q: f64) -> f64 {
    let mut v: Vec<f64> = values.into_iter().filter(|x| !x.is_nan()).collect();
    v.sort_by(f64::total_cmp);
    quantile_sorted(&v, q)
}

/// The median of `values` (NaN ones are left out; NaN if none is left).
pub fn median(values: impl IntoIterator<Item = f64>) -> f64 {
    quantile(values, 0.5)
}

/// The q-quantile of sorted `v` (NaN if it is empty).
pub fn quantile_sorted(v: &[f64], q: f64) -> f64 {
    let Some(&last) = v.last() else {
        return f64::NAN;
    };
    let rank = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let below = rank.floor() as usize;
    let Some(&above) = v.get(below + 1) else {
        return last;
    };
    v[below] + (above - v[below]) * (rank - below as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        assert_eq!(median([3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median([4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(quantile([0.0, 10.0], 0.9), 9.0);
        assert_eq!(quantile([5.0], 0.99), 5.0);
        assert!(median([f64::NAN]).is_nan());
        assert!(median(std::iter::empty()).is_nan());
        assert_eq!(median([f64::NAN, 1.0, 3.0]), 2.0);
    }
}
