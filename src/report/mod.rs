//! Reports: `reports/<experiment>/report.md` from `results.parquet` (polars tables: medians
//! over repeats with min–max spread), figures (plotters, SVG and PNG), the Pareto table, the
//! seed report's tables beside ours, provenance (commit, date, host, device) and the command
//! that reproduces it. The only module that touches polars and plotters.

pub mod figure;
pub mod seed;
pub mod table;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::experiment::spec::{self, Experiment, ParetoSpec, PlotSpec};
use crate::experiment::{results as frame, RunRecord};
use figure::{Figure, Series};
use table::{cell, describe, header, PointStats};

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{0}: run `sph exp run` first, it writes the experiment copy and the results")]
    Missing(PathBuf),
    #[error("the experiment copy in the report folder is invalid: {0}")]
    Experiment(String),
    #[error(transparent)]
    Results(#[from] crate::experiment::ExperimentError),
    #[error("{0}")]
    Table(#[from] polars::prelude::PolarsError),
    #[error("figure {0}")]
    Figure(String),
    #[error("cannot write {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

/// Writes `dir/report.md` and its figures from `dir/experiment.kdl` and `dir/results.parquet`.
pub fn write(dir: &Path) -> Result<PathBuf, ReportError> {
    let (exp_path, results) = (dir.join("experiment.kdl"), dir.join("results.parquet"));
    for p in [&exp_path, &results] {
        if !p.exists() {
            return Err(ReportError::Missing(p.clone()));
        }
    }
    let text =
        std::fs::read_to_string(&exp_path).map_err(|source| ReportError::Io { path: exp_path.clone(), source })?;
    let exp = spec::parse(&exp_path, &text).map_err(|e| ReportError::Experiment(format!("{e:?}")))?;
    let df = frame::read_frame(&results)?;
    let records: Vec<RunRecord> = frame::from_frame(&df).map_err(|e| ReportError::Experiment(e.to_string()))?;
    let stats = table::point_stats(&df)?;
    let mut md = header_section(&exp, &records, dir);
    for t in &exp.tables {
        md.push_str(&format!("\n## Table: {}\n\n", t.name));
        md.push_str(&table::markdown(&stats, &t.columns));
    }
    for p in &exp.pareto {
        md.push_str(&pareto_section(p, &stats, dir)?);
    }
    if let Some(s) = &exp.seed {
        md.push_str(&format!(
            "\n## The seed report's Table {} beside ours\n\nSeed: Ren & Guo (2014), GTX 680s on Triton (../shared/seed/report.txt); ours: medians of this report's runs.\n\n",
            s.table
        ));
        md.push_str(&seed::side_by_side(s.table, &stats, s.by.as_deref()));
    }
    if !exp.plots.is_empty() {
        md.push_str("\n## Figures\n\nMedians over repeats; error bars span the minimum to the maximum.\n");
    }
    for p in &exp.plots {
        figure::write(&dir.join(&p.name), &plot_figure(p, &stats)).map_err(ReportError::Figure)?;
        md.push_str(&format!("\n### {}\n\n![{}]({}.svg)\n\n[PNG]({}.png)\n", p.name, p.name, p.name, p.name));
    }
    let failed: Vec<&RunRecord> = records.iter().filter(|r| r.status != "ok").collect();
    if !failed.is_empty() {
        md.push_str("\n## Failed runs\n\n| point | repeat | error |\n|---|---|---|\n");
        for r in failed {
            let error = r.error.as_deref().unwrap_or("").replace('\n', " ").replace('|', "\\|");
            md.push_str(&format!("| {} | {} | {} |\n", r.point, r.repeat, error));
        }
    }
    let path = dir.join("report.md");
    crate::io::atomic::write(&path, md).map_err(|source| ReportError::Io { path: path.clone(), source })?;
    Ok(path)
}

fn distinct<'a>(records: &'a [RunRecord], f: impl Fn(&'a RunRecord) -> &'a str) -> String {
    let set: BTreeSet<&str> = records.iter().map(f).filter(|s| !s.is_empty()).collect();
    if set.is_empty() {
        "–".into()
    } else {
        set.into_iter().collect::<Vec<_>>().join("; ")
    }
}

fn header_section(exp: &Experiment, records: &[RunRecord], dir: &Path) -> String {
    let profile = records.iter().map(|r| r.profile.as_str()).find(|p| *p != spec::FULL);
    let file = records.first().map_or(format!("experiments/{}.kdl", exp.name), |r| r.experiment_file.clone());
    let ok = records.iter().filter(|r| r.status == "ok").count();
    let dates: BTreeSet<&str> = records.iter().map(|r| r.date.as_str()).collect();
    let (first, last) = (dates.first().copied().unwrap_or("–"), dates.last().copied().unwrap_or("–"));
    let mut md = format!("# {}{}\n\n", exp.name, profile.map(|p| format!(" ({p} profile)")).unwrap_or_default());
    if !exp.description.is_empty() {
        md.push_str(&format!("{}\n\n", exp.description));
    }
    if let Some(p) = profile.and_then(|p| exp.profile(p)).filter(|p| !p.description.is_empty()) {
        md.push_str(&format!("**The `{}` profile:** {}\n\n", p.name, p.description));
    }
    md.push_str(&format!(
        "- Reproduce: `sph exp run {file}{}` (runs what is missing, then writes this report; `sph report {}` redraws it)\n",
        match profile {
            Some(spec::QUICK) => " --quick".to_string(),
            Some(p) => format!(" --profile {p}"),
            None => String::new(),
        },
        dir.display()
    ));
    md.push_str(&format!("- Device: {}\n", distinct(records, |r| r.device.as_str())));
    md.push_str(&format!(
        "- Host: {}; CPU: {}\n",
        distinct(records, |r| r.host.as_str()),
        distinct(records, |r| r.cpu.as_str())
    ));
    md.push_str(&format!("- Commit: {}; dates (UTC): {first} to {last}\n", distinct(records, |r| r.commit.as_str())));
    md.push_str(&format!(
        "- Runs: {ok} ok, {} failed; cells are medians over repeats, with the min–max spread in parentheses when repeats differ; times per step are medians over the measured steps (after the warm-up)\n",
        records.len() - ok
    ));
    md
}

/// Points (x, y median, y min, y max) of one series.
fn series_points(stats: &[&PointStats], x: &str, y: &str) -> Vec<(f64, f64, f64, f64)> {
    let (_, _, scale) = describe(y);
    let (_, _, x_scale) = describe(x);
    let mut pts: Vec<(f64, f64, f64, f64)> = stats
        .iter()
        .filter_map(|s| {
            let xv = s.number(x)? * x_scale;
            let &(m, lo, hi) = s.values.get(y)?;
            Some((xv, m * scale, lo * scale, hi * scale))
        })
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    pts
}

fn plot_figure(p: &PlotSpec, stats: &[PointStats]) -> Figure {
    let mut groups: Vec<(String, Vec<&PointStats>)> = Vec::new();
    for s in stats {
        let key = p.series.as_deref().map(|c| s.label(c)).unwrap_or_default();
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(s),
            None => groups.push((key, vec![s])),
        }
    }
    let series_name = |k: &str| match &p.series {
        Some(c) => format!("{} = {k}", c.trim_start_matches("sweep.")),
        None => String::new(),
    };
    Figure {
        title: format!("{} vs {}", describe(&p.y).0, describe(&p.x).0),
        x_label: header(&p.x),
        y_label: header(&p.y),
        log_x: p.log_x,
        log_y: p.log_y,
        series: groups
            .iter()
            .map(|(k, v)| Series { name: series_name(k), points: series_points(v, &p.x, &p.y), line: true })
            .collect(),
    }
}

/// The points that no other point beats on both cost and error (lower is better for both).
pub fn pareto_front<'a>(stats: &'a [PointStats], cost: &str, error: &str) -> Vec<(&'a PointStats, bool)> {
    let scored: Vec<(&PointStats, f64, f64)> =
        stats.iter().filter_map(|s| Some((s, s.median(cost)?, s.median(error)?))).collect();
    let mut out: Vec<(&PointStats, bool)> = scored
        .iter()
        .map(|&(s, c, e)| {
            let dominated = scored.iter().any(|&(_, c2, e2)| c2 <= c && e2 <= e && (c2 < c || e2 < e));
            (s, !dominated)
        })
        .collect();
    out.sort_by(|a, b| a.0.median(cost).unwrap_or(0.0).total_cmp(&b.0.median(cost).unwrap_or(0.0)));
    out
}

fn pareto_section(p: &ParetoSpec, stats: &[PointStats], dir: &Path) -> Result<String, ReportError> {
    let front = pareto_front(stats, &p.cost, &p.error);
    let mut md = format!(
        "\n## Which settings are worth it: {}\n\nA setting is worth it when no other costs less and errs less (the Pareto front of {} over {}); sorted by cost.\n\n",
        p.name,
        describe(&p.error).0,
        describe(&p.cost).0
    );
    let sweeps: Vec<String> = stats.first().map(|s| s.params.keys().cloned().collect()).unwrap_or_default();
    let columns: Vec<&str> = sweeps.iter().map(String::as_str).chain([p.cost.as_str(), p.error.as_str()]).collect();
    md.push_str(&format!(
        "| {} | worth it |\n|{}---|\n",
        columns.iter().map(|c| header(c)).collect::<Vec<_>>().join(" | "),
        "---|".repeat(columns.len())
    ));
    for (s, efficient) in &front {
        let cells: Vec<String> = columns.iter().map(|c| cell(s, c)).collect();
        md.push_str(&format!("| {} | {} |\n", cells.join(" | "), if *efficient { "yes" } else { "no" }));
    }
    let point = |s: &PointStats| -> Option<(f64, f64, f64, f64)> {
        let (_, _, cs) = describe(&p.cost);
        let (_, _, es) = describe(&p.error);
        let &(m, lo, hi) = s.values.get(&p.error)?;
        Some((s.median(&p.cost)? * cs, m * es, lo * es, hi * es))
    };
    let figure = Figure {
        title: format!("{} vs {}", describe(&p.error).0, describe(&p.cost).0),
        x_label: header(&p.cost),
        y_label: header(&p.error),
        log_x: true,
        log_y: false,
        series: vec![
            Series {
                name: "all settings".into(),
                points: front.iter().filter_map(|(s, _)| point(s)).collect(),
                line: false,
            },
            Series {
                name: "Pareto front".into(),
                points: front.iter().filter(|(_, e)| *e).filter_map(|(s, _)| point(s)).collect(),
                line: true,
            },
        ],
    };
    figure::write(&dir.join(&p.name), &figure).map_err(ReportError::Figure)?;
    md.push_str(&format!("\n![{}]({}.svg)\n\n[PNG]({}.png)\n", p.name, p.name, p.name));
    let best = front.iter().filter(|(_, e)| *e).map(|(s, _)| s.point.as_str()).collect::<Vec<_>>();
    md.push_str(&format!("\nOn the front: {}.\n", if best.is_empty() { "none".into() } else { best.join("; ") }));
    Ok(md)
}
