//! The seed report's tables (Ren & Guo 2014, CS240A, section 4; GTX 680s on Triton) as data,
//! and markdown that puts each beside the same quantities of our runs.

use super::table::{fmt_num, PointStats};

/// Table 1, one GPU: (million particles, ms per step, million particles per second).
pub const TABLE_1: [(f64, f64, f64); 13] = [
    (0.1, 37.83, 2.644),
    (0.2, 79.49, 2.516),
    (0.3, 130.15, 2.305),
    (0.4, 170.29, 2.349),
    (0.5, 207.06, 2.415),
    (0.6, 247.40, 2.425),
    (0.7, 301.19, 2.324),
    (0.8, 324.50, 2.465),
    (0.9, 361.32, 2.491),
    (1.0, 413.43, 2.419),
    (2.0, 793.22, 2.521),
    (3.0, 1260.19, 2.381),
    (4.0, 1656.91, 2.414),
];

/// Table 2, fixed 4 GPUs: (million particles, ms, MP/s, single-GPU ms, speed-up).
pub const TABLE_2: [(f64, f64, f64, f64, f64); 13] = [
    (0.1, 51.74, 1.933, 37.83, 0.73),
    (0.2, 97.51, 2.051, 79.49, 0.82),
    (0.3, 204.27, 1.469, 130.15, 0.64),
    (0.4, 163.65, 2.444, 170.29, 1.04),
    (0.5, 139.30, 3.589, 207.06, 1.49),
    (0.6, 183.43, 3.271, 247.40, 1.35),
    (0.7, 200.49, 3.491, 301.19, 1.50),
    (0.8, 359.01, 2.228, 324.50, 0.90),
    (0.9, 218.18, 4.125, 361.32, 1.66),
    (1.0, 239.49, 4.176, 413.43, 1.73),
    (2.0, 514.50, 3.887, 793.22, 1.54),
    (3.0, 547.52, 5.479, 1260.19, 2.30),
    (4.0, 726.77, 5.504, 1656.91, 2.28),
];

/// Table 3, strong scaling of 8M particles (400 x 200 x 100): (GPUs, ms, exchange, ghost,
/// parallel efficiency). Exchange and ghost are as printed (times in ms beside the step time).
pub const TABLE_3: [(u32, f64, f64, f64, f64); 8] = [
    (1, 3313.76, 482.96, 13.98, 1.00),
    (2, 2003.98, 380.70, 40.27, 0.83),
    (3, 1353.78, 270.90, 44.95, 0.82),
    (4, 1084.30, 266.74, 47.49, 0.76),
    (5, 855.39, 179.36, 47.63, 0.77),
    (6, 740.29, 168.89, 45.01, 0.75),
    (7, 642.56, 145.41, 46.06, 0.74),
    (8, 559.21, 124.17, 42.12, 0.74),
];

/// Table 4, weak scaling: (GPUs, running time, exchange, ghost particles, efficiency), as
/// printed.
pub const TABLE_4: [(u32, f64, f64, f64, f64); 8] = [
    (1, 399.82, 60.53, 1.77, 1.00),
    (2, 459.76, 76.71, 12.92, 0.87),
    (3, 514.68, 119.67, 22.09, 0.78),
    (4, 511.81, 113.92, 22.46, 0.78),
    (5, 518.24, 109.35, 27.94, 0.77),
    (6, 513.26, 101.86, 29.38, 0.78),
    (7, 505.19, 97.10, 31.99, 0.79),
    (8, 526.61, 100.92, 33.52, 0.76),
];

fn ranks(s: &PointStats) -> u32 {
    s.median("ranks").unwrap_or(1.0) as u32
}

/// Our point with `ranks` ranks nearest to `millions` particles, within 5 %: the box lattice rounds
/// a requested count by under 2 %, so only the same requested size matches.
fn nearest(stats: &[PointStats], millions: f64, ranks_wanted: u32) -> Option<&PointStats> {
    let off = |s: &PointStats| (s.median("particles").unwrap_or(0.0) / 1e6 - millions).abs();
    stats
        .iter()
        .filter(|s| ranks(s) == ranks_wanted)
        .min_by(|a, b| off(a).total_cmp(&off(b)))
        .filter(|s| off(s) < 0.05 * millions)
}

fn ms(s: &PointStats) -> f64 {
    s.median("step_seconds").unwrap_or(f64::NAN) * 1e3
}

/// Markdown: seed table `table` beside our points; `by` splits tables 3 and 4 by a sweep.
pub fn side_by_side(table: u32, stats: &[PointStats], by: Option<&str>) -> String {
    let mut out = String::new();
    match table {
        1 => {
            out.push_str("| particles (M) | seed ms/step | seed updates/s | our particles | our ms/step | our updates/s | speed-up per particle |\n|---|---|---|---|---|---|---|\n");
            for (m, seed_ms, mps) in TABLE_1 {
                let row = match nearest(stats, m, 1) {
                    Some(s) => {
                        let n = s.median("particles").unwrap_or(0.0);
                        let speedup = seed_ms / ms(s) * n / (m * 1e6);
                        format!(
                            "{} | {} | {} | {}x",
                            fmt_num(n),
                            fmt_num(ms(s)),
                            fmt_num(n / (ms(s) * 1e-3)),
                            fmt_num(speedup)
                        )
                    }
                    None => "– | – | – | –".into(),
                };
                out.push_str(&format!("| {m} | {seed_ms} | {} | {row} |\n", fmt_num(mps * 1e6)));
            }
        }
        2 => {
            out.push_str("| particles (M) | seed ms (4 GPUs) | seed MP/s | seed single ms | seed speed-up | our ms (4 ranks) | our MP/s | our single ms | our speed-up |\n|---|---|---|---|---|---|---|---|---|\n");
            for (m, seed_ms, mps, single, speedup) in TABLE_2 {
                let row = match (nearest(stats, m, 4), nearest(stats, m, 1)) {
                    (Some(four), one) => {
                        let n = four.median("particles").unwrap_or(0.0);
                        let (one_ms, ours) =
                            one.map_or(("–".into(), "–".into()), |o| (fmt_num(ms(o)), fmt_num(ms(o) / ms(four))));
                        format!("{} | {} | {one_ms} | {ours}", fmt_num(ms(four)), fmt_num(n / (ms(four) * 1e3)))
                    }
                    (None, _) => "– | – | – | –".into(),
                };
                out.push_str(&format!("| {m} | {seed_ms} | {mps} | {single} | {speedup} | {row} |\n"));
            }
        }
        3 | 4 => {
            let strong = table == 3;
            let groups: Vec<String> = by.map_or(vec![String::new()], |b| {
                let mut g: Vec<String> = stats.iter().map(|s| s.label(b)).collect();
                g.dedup();
                g
            });
            for g in groups {
                let rows: Vec<&PointStats> = stats.iter().filter(|s| by.is_none_or(|b| s.label(b) == g)).collect();
                let t1 = rows.iter().find(|s| ranks(s) == 1).map(|s| ms(s));
                if let Some(b) = by {
                    out.push_str(&format!("\n{} = {g}:\n\n", b.trim_start_matches("sweep.")));
                }
                out.push_str("| ranks | seed ms | seed exchange | seed ghost | seed efficiency | our ms | our exchange ms | our ghosts/rank | our efficiency |\n|---|---|---|---|---|---|---|---|---|\n");
                for (gpus, seed_ms, exchange, ghost, eff) in if strong { TABLE_3 } else { TABLE_4 } {
                    let ours = rows.iter().find(|s| ranks(s) == gpus).map_or("– | – | – | –".into(), |s| {
                        let r = f64::from(gpus);
                        let efficiency = t1.map_or(f64::NAN, |t1| if strong { t1 / (r * ms(s)) } else { t1 / ms(s) });
                        let ghosts = s.median("ghosts").map_or("–".into(), fmt_num);
                        format!(
                            "{} | {} | {ghosts} | {}",
                            fmt_num(ms(s)),
                            fmt_num(s.median("exchange").unwrap_or(0.0) * 1e3),
                            fmt_num(efficiency)
                        )
                    });
                    out.push_str(&format!("| {gpus} | {seed_ms} | {exchange} | {ghost} | {eff} | {ours} |\n"));
                }
            }
        }
        _ => {}
    }
    out
}
