//! Evaluation metrics shared by tests, the demo and the fidelity study.

/// Area under the ROC curve of `scores` against binary `labels` (true =
/// positive), by the Mann-Whitney statistic with ties counted one half.
/// Returns `None` unless both classes are present. Scores are ranked by
/// `f64::total_cmp`, which puts NaN above every number: callers check
/// for NaN (the Python binding refuses it).
///
/// # Panics
/// When `scores` and `labels` differ in length.
pub fn roc_auc(scores: &[f64], labels: &[bool]) -> Option<f64> {
    assert_eq!(scores.len(), labels.len(), "roc_auc: lengths differ");
    let n_pos = labels.iter().filter(|&&l| l).count();
    let n_neg = labels.len() - n_pos;
    if n_pos == 0 || n_neg == 0 {
        return None;
    }
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    // Average ranks (1-based) over runs of equal scores.
    let mut rank_sum_pos = 0.0;
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && scores[order[j + 1]] == scores[order[i]] {
            j += 1;
        }
        let avg_rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            if labels[k] {
                rank_sum_pos += avg_rank;
            }
        }
        i = j + 1;
    }
    let u = rank_sum_pos - (n_pos * (n_pos + 1)) as f64 / 2.0;
    Some(u / (n_pos as f64 * n_neg as f64))
}

/// Pearson correlation coefficient
/// `r = sum (a - ma)(b - mb) / (sqrt(sum (a - ma)^2) sqrt(sum (b - mb)^2))`,
/// in `[-1, 1]`; `None` if either input is constant (all values equal, or
/// empty). Each input is scaled by its largest magnitude first (a constant
/// one becomes exactly +-1, its deviations exactly 0) and its mean corrected
/// by a second pass, so that values near `f64`'s range limits neither
/// overflow nor underflow and a constant input is not read as one with a
/// rounding residue.
///
/// # Panics
/// When `a` and `b` differ in length.
pub fn pearson(a: &[f64], b: &[f64]) -> Option<f64> {
    assert_eq!(a.len(), b.len(), "pearson: lengths differ");
    if a.is_empty() {
        return None;
    }
    let centred = |v: &[f64]| -> Vec<f64> {
        let scale = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if scale == 0.0 {
            return vec![0.0; v.len()]; // all zeros: constant
        }
        let n = v.len() as f64;
        let mean = v.iter().map(|x| x / scale).sum::<f64>() / n;
        let mean = mean + v.iter().map(|x| x / scale - mean).sum::<f64>() / n;
        v.iter().map(|x| x / scale - mean).collect()
    };
    let (da, db) = (centred(a), centred(b));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in da.iter().zip(&db) {
        sab += x * y;
        saa += x * x;
        sbb += y * y;
    }
    if saa == 0.0 || sbb == 0.0 {
        return None;
    }
    Some((sab / (saa.sqrt() * sbb.sqrt())).clamp(-1.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pearson_is_in_range_and_none_only_for_constant_input() {
        // Naive sums read a constant input as 0 (a rounding residue of its
        // mean), tiny and huge values as inf / NaN / None, exact lines as
        // above 1.
        assert_eq!(pearson(&[0.1, 0.1, 0.1], &[1.0, 2.0, 3.0]), None);
        assert_eq!(pearson(&[1.0, 2.0, 3.0], &[0.0, 0.0, 0.0]), None);
        assert_eq!(pearson(&[-7e300; 4], &[1.0, 2.0, 3.0, 4.0]), None);
        assert_eq!(pearson(&[], &[]), None);
        let line = |s: f64| [s, 2.0 * s, 3.0 * s];
        for s in [1e-200, 1e-160, 1.0, 1e160, 1e300] {
            let r = pearson(&line(s), &[1.0, 2.0, 3.0]).unwrap();
            assert!((r - 1.0).abs() < 1e-15, "scale {s}: {r}");
        }
        let r = pearson(&[1e160, -1e160], &[1e160, -1e160]).unwrap();
        assert!((r - 1.0).abs() < 1e-15, "{r}");
        for n in 2..200 {
            let a: Vec<f64> = (0..n).map(|i| i as f64 * 0.1 + 0.3).collect();
            let b: Vec<f64> = (0..n).map(|i| i as f64 * 0.7 + 0.1).collect();
            let r = pearson(&a, &b).unwrap();
            assert!(r <= 1.0 && r > 1.0 - 1e-14, "n {n}: {r}");
            let minus: Vec<f64> = b.iter().map(|x| -x).collect();
            assert!(pearson(&a, &minus).unwrap() >= -1.0);
        }
    }

    #[test]
    fn auc_of_perfect_random_and_tied_rankings() {
        let labels = [false, false, true, true];
        assert_eq!(roc_auc(&[0.1, 0.2, 0.8, 0.9], &labels), Some(1.0));
        assert_eq!(roc_auc(&[0.9, 0.8, 0.2, 0.1], &labels), Some(0.0));
        assert_eq!(roc_auc(&[0.5; 4], &labels), Some(0.5));
        // One positive below one negative: 3 of 4 pairs ordered.
        assert_eq!(roc_auc(&[0.1, 0.6, 0.5, 0.9], &labels), Some(0.75));
        assert_eq!(roc_auc(&[0.1, 0.2], &[true, true]), None);
    }

    #[test]
    fn pearson_of_linear_and_constant_inputs() {
        let a = [1.0, 2.0, 3.0, 4.0];
        assert!((pearson(&a, &[2.0, 4.0, 6.0, 8.0]).unwrap() - 1.0).abs() < 1e-12);
        assert!((pearson(&a, &[-1.0, -2.0, -3.0, -4.0]).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(pearson(&a, &[1.0; 4]), None);
    }
}
