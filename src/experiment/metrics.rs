//! Error metrics of a run against measured data: the surge front of a dam break against
//! Martin & Moyce (1952), in their normalised units Z = x / a, T = t sqrt(g / a) (a the initial
//! column width). One implementation for the validation test and the accuracy-cost experiment.

use std::path::Path;

/// The reference curve (T, Z) from a CSV file whose data lines start with a digit (header and
/// comment lines are skipped).
pub fn read_curve(path: &Path) -> Result<Vec<(f64, f64)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    text.lines()
        .filter(|l| l.starts_with(|c: char| c.is_ascii_digit()))
        .map(|l| {
            let (t, z) = l.split_once(',').ok_or_else(|| format!("{}: `{l}` is not `T,Z`", path.display()))?;
            let parse = |s: &str| s.trim().parse::<f64>().map_err(|e| format!("{}: `{l}`: {e}", path.display()));
            Ok((parse(t)?, parse(z)?))
        })
        .collect()
}

/// A simulated front (t \[s\], x \[m\]) in normalised units (T, Z) for column width `a` \[m\]
/// and gravity `g` \[m/s^2\].
pub fn normalise(samples: &[(f64, f64)], a: f64, g: f64) -> Vec<(f64, f64)> {
    let rate = (g / a).sqrt();
    samples.iter().map(|&(t, x)| (t * rate, x / a)).collect()
}

/// The simulated curve linearly interpolated at each reference T up to `t_max`:
/// (T, Z measured, Z simulated). Reference points beyond the simulated time are left out.
pub fn compare(simulated: &[(f64, f64)], reference: &[(f64, f64)], t_max: f64) -> Vec<(f64, f64, f64)> {
    let Some(&(t_last, _)) = simulated.last() else { return Vec::new() };
    reference
        .iter()
        .filter(|(t, _)| *t <= t_max && *t <= t_last)
        .map(|&(t, z)| {
            let i = simulated.partition_point(|(ct, _)| *ct < t).min(simulated.len() - 1);
            let (t0, z0) = simulated[i.saturating_sub(1)];
            let (t1, z1) = simulated[i];
            let zi = if t1 > t0 { z0 + (z1 - z0) * (t - t0) / (t1 - t0) } else { z1 };
            (t, z, zi)
        })
        .collect()
}

/// Root mean square of (simulated - measured) over the compared points (`None` for none).
pub fn rms(pairs: &[(f64, f64, f64)]) -> Option<f64> {
    if pairs.is_empty() {
        return None;
    }
    Some((pairs.iter().map(|(_, z, zi)| (zi - z).powi(2)).sum::<f64>() / pairs.len() as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_of_a_shifted_line_is_the_shift() {
        let reference: Vec<(f64, f64)> = (0..10).map(|i| (i as f64 * 0.3, 1.0 + i as f64 * 0.3)).collect();
        let simulated: Vec<(f64, f64)> = (0..100).map(|i| (i as f64 * 0.05, 1.1 + i as f64 * 0.05)).collect();
        let pairs = compare(&simulated, &reference, 2.0);
        assert_eq!(pairs.len(), 7, "T = 0, 0.3, ..., 1.8");
        assert!((rms(&pairs).unwrap() - 0.1).abs() < 1e-12);
        assert_eq!(rms(&[]), None);
    }

    #[test]
    fn normalised_units() {
        let n = normalise(&[(1.0, 0.5)], 0.5, 2.0);
        assert_eq!(n, vec![(2.0, 1.0)]);
    }
}
