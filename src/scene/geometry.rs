//! Initial particle lattices: fluid blocks, tank walls and solid boxes.
//!
//! Fluid particles sit on a cubic lattice of the scene's spacing s, starting s/2 inside each
//! block's lower corner (so a block flush against a wall keeps the lattice distance s to the
//! first wall layer). Boundary particles (Akinci et al. 2012) are `layers` lattice layers behind
//! every closed tank face, edges and corners included, and `layers` layers under the surface of
//! every solid box; each boundary particle carries the volume of its lattice cell. Counting uses the same per-axis coordinate lists as generation, so the
//! memory check in `scene::validate` and the solver agree exactly.

use super::model::{Scene, Vec3};

/// Per-axis coordinates of `n = floor(extent / s)` fluid particles, starting at min + s/2.
fn fluid_axis(min: f64, max: f64, s: f64) -> Vec<f64> {
    let n = ((max - min) / s + 1e-6).floor().max(1.0) as usize;
    (0..n).map(|i| min + (i as f64 + 0.5) * s).collect()
}

/// One coordinate of a boundary lattice along one axis.
#[derive(Debug, Clone, Copy)]
struct AxisPoint {
    coord: f64,
    /// In a wall layer (rather than the lattice along the wall).
    wall: bool,
    /// The lattice spacing there (the sample's extent along this axis).
    spacing: f64,
}

/// Per-axis coordinates of a wall shell: `lower` layers below `min`, the inner lattice (spacing
/// extent / round(extent / s)), `upper` layers above `max`.
fn shell_axis(min: f64, max: f64, s: f64, lower: u32, upper: u32) -> Vec<AxisPoint> {
    let n_in = ((max - min) / s).round().max(1.0) as usize;
    let d = (max - min) / n_in as f64;
    let wall = |coord| AxisPoint { coord, wall: true, spacing: s };
    let mut out: Vec<AxisPoint> = (0..lower).rev().map(|k| wall(min - (k as f64 + 0.5) * s)).collect();
    out.extend((0..n_in).map(|i| AxisPoint { coord: min + (i as f64 + 0.5) * d, wall: false, spacing: d }));
    out.extend((0..upper).map(|k| wall(max + (k as f64 + 0.5) * s)));
    out
}

/// Per-axis coordinates inside a solid box, marked as wall when within `layers` of a face.
fn solid_axis(min: f64, max: f64, s: f64, layers: u32) -> Vec<AxisPoint> {
    let n = ((max - min) / s).round().max(1.0) as usize;
    let d = (max - min) / n as f64;
    let l = layers as usize;
    (0..n).map(|i| AxisPoint { coord: min + (i as f64 + 0.5) * d, wall: i < l || i + l >= n, spacing: d }).collect()
}

fn product3<T: Copy>(axes: &[Vec<T>; 3], mut visit: impl FnMut([T; 3])) {
    for &z in &axes[2] {
        for &y in &axes[1] {
            for &x in &axes[0] {
                visit([x, y, z]);
            }
        }
    }
}

/// Visits the points (position, cell volume) of a shell product whose coordinate on some axis
/// is a wall coordinate, in O(shell) time: rows off the wall in y and z visit only their wall
/// x coordinates.
fn visit_shell(axes: &[Vec<AxisPoint>; 3], visit: &mut impl FnMut(Vec3, f64)) {
    let wall_x: Vec<AxisPoint> = axes[0].iter().filter(|c| c.wall).copied().collect();
    for z in &axes[2] {
        for y in &axes[1] {
            for x in if z.wall || y.wall { &axes[0] } else { &wall_x } {
                visit([x.coord, y.coord, z.coord], x.spacing * y.spacing * z.spacing);
            }
        }
    }
}

/// Visits every boundary particle (position, lattice cell volume) of the scene.
fn visit_boundary(scene: &Scene, mut visit: impl FnMut(Vec3, f64)) {
    let s = scene.fluid.spacing;
    let layers = scene.boundary.layers;
    if let Some(tank) = &scene.boundary.tank {
        let axes: [Vec<AxisPoint>; 3] = std::array::from_fn(|a| {
            let closed = |face: usize| !tank.open[face] && !scene.boundary.periodic[a];
            let lower = if closed(2 * a) { layers } else { 0 };
            let upper = if closed(2 * a + 1) { layers } else { 0 };
            shell_axis(tank.min[a], tank.max[a], s, lower, upper)
        });
        visit_shell(&axes, &mut visit);
    }
    for solid in &scene.boundary.solids {
        let axes: [Vec<AxisPoint>; 3] = std::array::from_fn(|a| solid_axis(solid.min[a], solid.max[a], s, layers));
        visit_shell(&axes, &mut visit);
    }
}

/// Fluid particles: positions and initial velocities, block by block.
pub fn fluid_particles(scene: &Scene) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let s = scene.fluid.spacing;
    let mut pos = Vec::with_capacity(count_fluid(scene) as usize);
    let mut vel = Vec::with_capacity(pos.capacity());
    for block in &scene.blocks {
        let axes: [Vec<f64>; 3] = std::array::from_fn(|a| fluid_axis(block.min[a], block.max[a], s));
        let v = block.velocity.map(|c| c as f32);
        product3(&axes, |p| {
            pos.push(p.map(|c| c as f32));
            vel.push(v);
        });
    }
    (pos, vel)
}

/// Boundary particle positions (walls and solids).
pub fn boundary_particles(scene: &Scene) -> Vec<[f32; 3]> {
    boundary_samples(scene).0
}

/// Boundary particle positions and the volumes V_b of their lattice cells \[m^3\]; the
/// pseudo-mass of Akinci et al. 2012 is Psi_b = rho0 V_b (on a complete regular lattice their
/// V_b = 1 / sum_k W_bk is this cell volume up to the lattice sum of the kernel; summing over
/// boundary neighbours alone would overestimate the volume of the layer facing the fluid, which
/// lacks its fluid-side neighbours).
pub fn boundary_samples(scene: &Scene) -> (Vec<[f32; 3]>, Vec<f32>) {
    let n = count_boundary(scene) as usize;
    let (mut pos, mut vol) = (Vec::with_capacity(n), Vec::with_capacity(n));
    visit_boundary(scene, |p, v| {
        pos.push(p.map(|c| c as f32));
        vol.push(v as f32);
    });
    (pos, vol)
}

/// Number of fluid particles the scene creates.
pub fn count_fluid(scene: &Scene) -> u64 {
    let s = scene.fluid.spacing;
    scene.blocks.iter().map(|b| (0..3).map(|a| fluid_axis(b.min[a], b.max[a], s).len() as u64).product::<u64>()).sum()
}

/// Number of boundary particles the scene creates.
pub fn count_boundary(scene: &Scene) -> u64 {
    let mut n = 0u64;
    visit_boundary(scene, |_, _| n += 1);
    n
}
