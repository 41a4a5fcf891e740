//! Tables: the successful runs of `results.parquet` grouped by point (polars), with the
//! median, minimum and maximum over repeats of every numeric column; markdown rendering with
//! units.

use std::collections::BTreeMap;

use polars::prelude::*;

use crate::backend::PhaseTimes;

/// One point's statistics over its repeats.
#[derive(Debug, Clone, PartialEq)]
pub struct PointStats {
    pub index: u64,
    pub point: String,
    /// `sweep.NAME` -> label.
    pub params: BTreeMap<String, String>,
    pub runs: u64,
    /// column -> (median, min, max).
    pub values: BTreeMap<String, (f64, f64, f64)>,
}

impl PointStats {
    pub fn median(&self, column: &str) -> Option<f64> {
        self.values.get(column).map(|v| v.0)
    }

    /// A column's value or, for `sweep.NAME`, the label read as a number.
    pub fn number(&self, column: &str) -> Option<f64> {
        self.median(column).or_else(|| self.params.get(column).and_then(|l| l.parse().ok()))
    }

    /// A column for grouping: the sweep label, or the median as text.
    pub fn label(&self, column: &str) -> String {
        self.params.get(column).cloned().or_else(|| self.median(column).map(fmt_num)).unwrap_or_default()
    }
}

/// Groups the runs with status "ok" by point: median, min and max of every numeric column. Eager
/// polars (columns read once, rows grouped here): the lazy engine would bring the streaming engine
/// and its cloud I/O stack into the build for one group-by of a few hundred rows.
pub fn point_stats(df: &DataFrame) -> PolarsResult<Vec<PointStats>> {
    if df.height() == 0 {
        return Ok(Vec::new());
    }
    let numeric: Vec<String> = df
        .columns()
        .iter()
        .filter(|c| c.dtype().is_primitive_numeric() && c.name().as_str() != "point_index")
        .map(|c| c.name().to_string())
        .collect();
    let sweeps: Vec<String> =
        df.get_column_names().iter().filter(|n| n.starts_with("sweep.")).map(|n| n.to_string()).collect();
    let floats = |name: &str| -> PolarsResult<Vec<Option<f64>>> {
        let column = df.column(name)?.cast(&DataType::Float64)?;
        let values = column.f64()?;
        Ok((0..values.len()).map(|i| values.get(i)).collect())
    };
    let texts = |name: &str| -> PolarsResult<Vec<String>> {
        let column = df.column(name)?.cast(&DataType::String)?;
        let values = column.str()?;
        Ok((0..values.len()).map(|i| values.get(i).unwrap_or_default().to_string()).collect())
    };
    let (index, point, status) = (floats("point_index")?, texts("point")?, texts("status")?);
    let labels: Vec<Vec<String>> = sweeps.iter().map(|n| texts(n)).collect::<PolarsResult<_>>()?;
    let columns: Vec<Vec<Option<f64>>> = numeric.iter().map(|c| floats(c)).collect::<PolarsResult<_>>()?;
    let mut groups: BTreeMap<(u64, String, Vec<String>), Vec<usize>> = BTreeMap::new();
    for row in (0..df.height()).filter(|&i| status[i] == "ok") {
        let key =
            (index[row].unwrap_or(0.0) as u64, point[row].clone(), labels.iter().map(|l| l[row].clone()).collect());
        groups.entry(key).or_default().push(row);
    }
    Ok(groups
        .into_iter()
        .map(|((index, point, labels), rows)| {
            let values = numeric
                .iter()
                .zip(&columns)
                .filter_map(|(name, column)| Some((name.clone(), spread(rows.iter().filter_map(|&r| column[r]))?)))
                .collect();
            PointStats {
                index,
                point,
                params: sweeps.iter().cloned().zip(labels).collect(),
                runs: rows.len() as u64,
                values,
            }
        })
        .collect())
}

/// (median, min, max) of the values (the median of an even count is the mean of the middle two),
/// `None` for none.
fn spread(values: impl Iterator<Item = f64>) -> Option<(f64, f64, f64)> {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let median = match n {
        0 => return None,
        _ if n % 2 == 1 => v[n / 2],
        _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    };
    Some((median, v[0], v[n - 1]))
}

/// Title, unit and scale of a result column for tables and axes.
pub fn describe(column: &str) -> (String, &'static str, f64) {
    let (title, unit, scale) = match column {
        "step_seconds" => ("time per step", "ms", 1e3),
        phase if PhaseTimes::NAMES.contains(&phase) || ["exchange", "migrate", "hidden"].contains(&phase) => {
            (column, "ms", 1e3)
        }
        "wall_seconds" => ("wall time", "s", 1.0),
        "sim_time" => ("simulated time", "s", 1.0),
        "particle_updates_per_second" => ("particle-updates/s", "1/s", 1.0),
        "interactions_per_second" => ("G interactions/s", "1e9/s", 1e-9),
        "front_rms" => ("front RMS error", "column widths a", 1.0),
        "height_rms" => ("column height RMS error", "column widths a", 1.0),
        "max_density_error" => ("max density error", "", 1.0),
        "mean_neighbours" => ("neighbours per particle", "", 1.0),
        "ghosts" => ("ghosts per rank", "particles", 1.0),
        "bytes_exchanged" => ("bytes exchanged", "MB", 1e-6),
        "imbalance" => ("imbalance max/mean", "", 1.0),
        "bytes_per_particle" => ("device bytes/particle", "B", 1.0),
        "render_seconds" => ("time per image", "ms", 1e3),
        "render_positions" => ("positions", "ms", 1e3),
        "render_volume" => ("density volume", "ms", 1e3),
        "render_trace" => ("rays", "ms", 1e3),
        "render_write" => ("PNG", "ms", 1e3),
        "render_per_step" => ("volume + rays per step", "steps", 1.0),
        "boundary_particles" => ("boundary particles", "", 1.0),
        other => (other.strip_prefix("sweep.").unwrap_or(other), "", 1.0),
    };
    (title.to_string(), unit, scale)
}

/// A column header with its unit: "time per step (ms)"; a sweep's labels "particles (sweep)".
pub fn header(column: &str) -> String {
    if let Some(name) = column.strip_prefix("sweep.") {
        return format!("{name} (sweep)");
    }
    match describe(column) {
        (title, "", _) => title,
        (title, unit, _) => format!("{title} ({unit})"),
    }
}

/// A number with 4 significant digits: integers as integers, very large or small in
/// scientific notation.
pub fn fmt_num(x: f64) -> String {
    let a = x.abs();
    if x == 0.0 {
        "0".into()
    } else if !x.is_finite() {
        x.to_string()
    } else if x.fract() == 0.0 && a < 1e7 {
        format!("{x:.0}")
    } else if (1e-3..1e5).contains(&a) {
        let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
        format!("{x:.decimals$}")
    } else {
        format!("{x:.3e}")
    }
}

/// A cell: the scaled median, with the min–max spread when the repeats differ.
pub fn cell(stats: &PointStats, column: &str) -> String {
    if let Some(label) = stats.params.get(column) {
        return label.clone();
    }
    let (_, _, scale) = describe(column);
    match stats.values.get(column) {
        None => "–".into(),
        Some(&(m, lo, hi)) if lo == hi => fmt_num(m * scale),
        Some(&(m, lo, hi)) => format!("{} ({}–{})", fmt_num(m * scale), fmt_num(lo * scale), fmt_num(hi * scale)),
    }
}

/// A markdown table: one row per point (its sweep labels first), the given columns.
pub fn markdown(stats: &[PointStats], columns: &[String]) -> String {
    let sweeps: Vec<String> = stats.first().map(|s| s.params.keys().cloned().collect()).unwrap_or_default();
    let shown: Vec<&String> = sweeps.iter().chain(columns.iter().filter(|c| !sweeps.contains(c))).collect();
    let mut out = format!("| {} | runs |\n", shown.iter().map(|c| header(c)).collect::<Vec<_>>().join(" | "));
    out.push_str(&format!("|{}---|\n", "---|".repeat(shown.len())));
    for s in stats {
        let cells: Vec<String> = shown.iter().map(|c| cell(s, c)).collect();
        out.push_str(&format!("| {} | {} |\n", cells.join(" | "), s.runs));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spread_of_repeats_is_median_min_max() {
        assert_eq!(spread([3.0, 1.0, 2.0].into_iter()), Some((2.0, 1.0, 3.0)));
        assert_eq!(spread([4.0, 1.0, 2.0, 3.0].into_iter()), Some((2.5, 1.0, 4.0)));
        assert_eq!(spread(std::iter::empty()), None);
    }

    #[test]
    fn numbers_keep_four_significant_digits() {
        assert_eq!(fmt_num(0.0), "0");
        assert_eq!(fmt_num(3.15712), "3.157");
        assert_eq!(fmt_num(0.0661), "0.06610");
        assert_eq!(fmt_num(1234.4), "1234");
        assert_eq!(fmt_num(8000000.0), "8000000");
        assert_eq!(fmt_num(3.2e7), "3.200e7");
        assert_eq!(fmt_num(97336.0), "97336");
        assert_eq!(fmt_num(1.249e9), "1.249e9");
    }
}
