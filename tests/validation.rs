//! Validation against references: the hydrostatic tank (p = rho0 g d at depth d, kinetic
//! energy decaying) and the Martin & Moyce (1952) square-column dam-break front.

mod common;

use common::{advance, shipped};
use sph::backend::cpu;
use sph::experiment::metrics;
use sph::scene::{BoundaryPressure, Probe};

#[test]
fn hydrostatic_tank_settles_to_rho_g_h() {
    let scene = shipped("experiments/scenes/hydrostatic.kdl", &[]);
    assert_eq!(scene.boundary.pressure, BoundaryPressure::Adami2012);
    let mut backend = cpu::build(&scene);
    let probes = scene.probes.clone();
    let mut samples: Vec<(f64, Vec<f64>)> = Vec::new();
    advance(&scene, backend.as_mut(), 0.6, |t, b| samples.push((t, b.probe(&probes))));
    let find = |f: fn(&Probe) -> bool| probes.iter().position(f).unwrap();
    let ke = find(|p| matches!(p, Probe::KineticEnergy { .. }));
    let surface = find(|p| matches!(p, Probe::WaterHeight { .. }));
    let penetration = find(|p| matches!(p, Probe::WallPenetration { .. }));
    // Average over the last 0.2 s: WCSPH pressure carries acoustic noise of several percent.
    let tail: Vec<&Vec<f64>> = samples.iter().filter(|(t, _)| *t > 0.4).map(|(_, v)| v).collect();
    let mean = |k: usize| tail.iter().map(|v| v[k]).sum::<f64>() / tail.len() as f64;
    let height = mean(surface);
    assert!((height - 0.1).abs() < 0.004, "the surface settled at {height} m (filled to 0.1 m)");
    // (z, mean pressure) of each gauge: on the floor, and in the water.
    type Gauges = Vec<(f64, f64)>;
    let (floor, gauges): (Gauges, Gauges) = probes
        .iter()
        .enumerate()
        .filter_map(|(k, p)| if let Probe::PressureAt { at, .. } = p { Some((at[2], mean(k))) } else { None })
        .partition(|&(z, _)| z == 0.0);
    for &(z, p) in &gauges {
        let expect = 1000.0 * 9.81 * (height - z);
        // 5 %: measured +2.3 % and +1.3 % at 12 and 20 spacings of depth, the same ~10 Pa over
        // rho g h at both (the gradient below is right), with the Shepard interpolation of the
        // summed density; the mirrored walls read +3.9 % at 20 spacings.
        assert!((p - expect).abs() < 0.05 * expect, "pressure at z = {z}: {p} Pa vs rho g h = {expect} Pa");
    }
    // The head between the gauges: 1 % (the goal). Measured -0.3 % with the extrapolated
    // walls; the mirrored ones (Akinci et al. 2012) give +8.8 %.
    let [(z_hi, p_hi), (z_lo, p_lo)] = gauges[..] else { panic!("two pressure gauges expected: {gauges:?}") };
    let (head, expect) = (p_lo - p_hi, 1000.0 * 9.81 * (z_hi - z_lo));
    assert!((head - expect).abs() < 0.01 * expect, "{head} Pa between z = {z_hi} and {z_lo}: rho g dz = {expect} Pa");
    // The floor carries the column's weight, rho0 g 0.1 m whatever the compression: the gauge on
    // it reads the fluid and the wall particles' extrapolated pressures.
    let [(_, p_floor)] = floor[..] else { panic!("one floor gauge expected: {floor:?}") };
    let weight = 1000.0 * 9.81 * 0.1;
    assert!((p_floor - weight).abs() < 0.02 * weight, "floor pressure {p_floor} Pa vs rho0 g H = {weight} Pa");
    let deepest = samples.iter().map(|(_, v)| v[penetration]).fold(0.0, f64::max);
    assert!(deepest < 0.1, "a particle reached {deepest} spacings into a wall");
    let peak = samples.iter().map(|(_, v)| v[ke]).fold(0.0, f64::max);
    let last = samples.last().unwrap().1[ke];
    assert!(peak > 0.0);
    assert!(last < 0.2 * peak, "kinetic energy did not decay: peak {peak} J, end {last} J");
}

#[test]
fn dam_break_front_follows_martin_and_moyce() {
    let a: f64 = 0.05715;
    let g: f64 = 9.81;
    let scene = shipped("experiments/scenes/dam-break.kdl", &[]);
    let mut backend = cpu::build(&scene);
    let front = scene.probes.iter().position(|p| matches!(p, Probe::SurgeFront { .. })).unwrap();
    let probes = scene.probes.clone();
    let mut front_x: Vec<(f64, f64)> = Vec::new();
    let t_end = 2.5 / (g / a).sqrt();
    advance(&scene, backend.as_mut(), t_end, |t, b| front_x.push((t, b.probe(&probes)[front])));
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mm1952_n2-1_a2.25in_front.csv");
    let reference = metrics::read_curve(&path).expect("validation data");
    let pairs = metrics::compare(&metrics::normalise(&front_x, a, g), &reference, 2.5);
    for &(t, _, zi) in &pairs {
        // The shallow-water limit dZ/dT = 2 bounds any physical front.
        assert!(zi <= 1.0 + 2.0 * t + 0.05, "front Z = {zi} at T = {t} beyond the shallow-water bound");
    }
    let count = pairs.len();
    let rms = metrics::rms(&pairs).expect("compared points");
    // Measured at a / s = 20 (3200 particles, Wendland C2 with support 2.6 s, alpha = 0.05):
    // RMS 0.066 a over T <= 3.2; the SPH front leads the experiment early on (its gate opening)
    // by up to 0.08 a. The bound leaves room for float32 reordering, not for a regression.
    assert!(count >= 12, "only {count} reference points compared");
    assert!(rms < 0.12, "RMS front error {rms} a");
}
