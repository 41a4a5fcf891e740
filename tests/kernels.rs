//! Smoothing-kernel tests (SPlisHSPlasH `KernelTests` style), for every kernel family:
//! normalisation (sum W V = 1), symmetric gradient (sum grad W V = 0), gradient consistency
//! (-sum x_ij (x) grad W_ij V = I), and grad W against a finite difference of W.

use sph::physics::kernels::{CubicSpline, Muller2003, SmoothingKernel, ViscosityLaplacian, WendlandC2};

const H: f32 = 0.1;

/// A function of r^2.
type Radial = Box<dyn Fn(f32) -> f32>;

fn kernels() -> Vec<(&'static str, Radial, Radial)> {
    fn boxed<K: SmoothingKernel>(k: K) -> (Radial, Radial) {
        (Box::new(move |r2| k.w(r2)), Box::new(move |r2| k.grad_factor(r2)))
    }
    let (m_w, m_g) = boxed(Muller2003::new(H));
    let (c_w, c_g) = boxed(CubicSpline::new(H));
    let (w_w, w_g) = boxed(WendlandC2::new(H));
    vec![("muller2003", m_w, m_g), ("cubic-spline", c_w, c_g), ("wendland-c2", w_w, w_g)]
}

/// Lattice offsets x_ij (spacing s) within the support, centre included, and the cell volume.
fn lattice(s: f32) -> (Vec<[f32; 3]>, f32) {
    let n = (H / s).ceil() as i32 + 1;
    let mut pts = Vec::new();
    for i in -n..=n {
        for j in -n..=n {
            for k in -n..=n {
                let p = [i as f32 * s, j as f32 * s, k as f32 * s];
                if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < H * H {
                    pts.push(p);
                }
            }
        }
    }
    (pts, s * s * s)
}

#[test]
fn kernels_are_normalised_on_a_fine_lattice() {
    // On a lattice of spacing H/40 the Riemann sum of a smooth compactly supported kernel is
    // accurate to well below 1e-3 (the poly6 and Wendland kernels are C2; the cubic spline C1).
    let (pts, vol) = lattice(H / 40.0);
    for (name, w, _) in kernels() {
        let sum: f64 = pts.iter().map(|p| (w(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) * vol) as f64).sum();
        assert!((sum - 1.0).abs() < 2e-3, "{name}: sum W V = {sum}");
    }
}

#[test]
fn kernel_gradients_are_antisymmetric_and_consistent() {
    let (pts, vol) = lattice(H / 30.0);
    for (name, _, g) in kernels() {
        let mut sum = [0f64; 3];
        let mut moment = [[0f64; 3]; 3];
        for p in &pts {
            let f = g(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
            for a in 0..3 {
                sum[a] += (f * p[a] * vol) as f64;
                for b in 0..3 {
                    // x_ij = -p for neighbour at offset p: -sum x_ij (x) grad W = sum p (x) F (-p)
                    moment[a][b] -= (p[a] * f * p[b] * vol) as f64;
                }
            }
        }
        for (a, row) in moment.iter().enumerate() {
            assert!(sum[a].abs() < 1e-6 / H as f64, "{name}: sum grad W V [{a}] = {}", sum[a]);
            for (b, m) in row.iter().enumerate() {
                let expect = if a == b { 1.0 } else { 0.0 };
                assert!((m - expect).abs() < 5e-3, "{name}: moment[{a}][{b}] = {m}");
            }
        }
    }
}

#[test]
fn gradients_match_finite_differences_of_w() {
    // Müller et al. 2003 take the gradient from the spiky kernel W = 15/(pi H^6) (H - r)^3, not
    // from poly6: check it against that kernel.
    let spiky = |r2: f32| {
        let d = (H - r2.sqrt()).max(0.0);
        15.0 / (std::f32::consts::PI * H.powi(6)) * d * d * d
    };
    for (name, w, g) in kernels() {
        let w: Radial = if name == "muller2003" { Box::new(spiky) } else { w };
        for frac in [0.05f32, 0.2, 0.35, 0.45, 0.55, 0.7, 0.9] {
            let r = frac * H;
            let dr = 1e-4 * H;
            let (wp, wm) = (w((r + dr) * (r + dr)) as f64, w((r - dr) * (r - dr)) as f64);
            let dwdr = (wp - wm) / (2.0 * dr as f64);
            let analytic = (g(r * r) * r) as f64; // grad W = F x, |grad W| = F r along x
            let scale = (w(0.0) as f64) / H as f64;
            assert!((dwdr - analytic).abs() < 2e-3 * scale, "{name} at r = {frac} H: dW/dr = {dwdr}, F r = {analytic}");
        }
        assert_eq!(w(H * H * 1.0001), 0.0, "{name}: W beyond the support");
        assert_eq!(g(H * H * 1.0001), 0.0, "{name}: grad W beyond the support");
        assert!(g(0.0).is_finite(), "{name}: grad factor at r = 0 is not finite");
    }
}

#[test]
fn viscosity_laplacian_is_the_laplacian_of_the_muller_viscosity_kernel() {
    // Müller et al. 2003: W_visc = 15/(2 pi H^3) (-r^3/(2H^3) + r^2/H^2 + H/(2r) - 1), whose
    // Laplacian 1/r^2 d/dr (r^2 dW/dr) is 45/(pi H^6) (H - r).
    let h = H as f64;
    let wv = |r: f64| {
        15.0 / (2.0 * std::f64::consts::PI * h.powi(3))
            * (-r.powi(3) / (2.0 * h.powi(3)) + r * r / (h * h) + h / (2.0 * r) - 1.0)
    };
    let lap = ViscosityLaplacian::new(H);
    for frac in [0.2f64, 0.4, 0.6, 0.8] {
        let r = frac * h;
        let d = 1e-4 * h;
        let dw = |r: f64| (wv(r + d) - wv(r - d)) / (2.0 * d);
        let fd = ((r + d) * (r + d) * dw(r + d) - (r - d) * (r - d) * dw(r - d)) / (2.0 * d * r * r);
        let analytic = lap.lap((r * r) as f32) as f64;
        assert!((fd - analytic).abs() < 1e-3 * analytic.abs(), "r = {frac} H: fd {fd} vs {analytic}");
    }
}
