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

/// Visits the boundary particles (position, lattice cell volume) in `region`, each axis's
/// lattice clipped to it first.
fn visit_boundary_in(scene: &Scene, region: &Region, mut visit: impl FnMut(Vec3, f64)) {
    let clip = |axes: [Vec<AxisPoint>; 3]| -> [Vec<AxisPoint>; 3] {
        let mut axes = axes;
        for (a, axis) in axes.iter_mut().enumerate() {
            axis.retain(|p| region.holds(a, p.coord as f32));
        }
        axes
    };
    let s = scene.fluid.spacing;
    let layers = scene.boundary.layers;
    if let Some(tank) = &scene.boundary.tank {
        let axes: [Vec<AxisPoint>; 3] = std::array::from_fn(|a| {
            let closed = |face: usize| !tank.open[face] && !scene.boundary.periodic[a];
            let lower = if closed(2 * a) { layers } else { 0 };
            let upper = if closed(2 * a + 1) { layers } else { 0 };
            shell_axis(tank.min[a], tank.max[a], s, lower, upper)
        });
        visit_shell(&clip(axes), &mut visit);
    }
    for solid in &scene.boundary.solids {
        let axes: [Vec<AxisPoint>; 3] = std::array::from_fn(|a| solid_axis(solid.min[a], solid.max[a], s, layers));
        visit_shell(&clip(axes), &mut visit);
    }
}

/// An axis-aligned box, its sides possibly at infinity: the part of space a rank generates or
/// holds particles in. Coordinates are compared as the f32 positions particles get.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Region {
    /// All of space.
    pub const ALL: Region = Region { min: [f64::NEG_INFINITY; 3], max: [f64::INFINITY; 3] };

    /// Whether the coordinate `c` (a particle's f32 coordinate) is inside along `axis`.
    pub fn holds(&self, axis: usize, c: f32) -> bool {
        let c = c as f64;
        self.min[axis] <= c && c <= self.max[axis]
    }

    /// The box grown by `by` on every side.
    pub fn grown(&self, by: f64) -> Region {
        Region { min: self.min.map(|c| c - by), max: self.max.map(|c| c + by) }
    }

    /// Whether `other` lies inside this box.
    pub fn covers(&self, other: &Region) -> bool {
        (0..3).all(|a| self.min[a] <= other.min[a] && other.max[a] <= self.max[a])
    }
}

/// The up axis of a scene with `gravity`: opposite its dominant component (z without gravity or
/// with none), and its sign (+1 when up is the axis' positive direction). Used by the parser
/// (water-height axes, wave-gauge lengths), the probes and the renderer's camera.
pub fn up(gravity: Option<Vec3>) -> (usize, f64) {
    let g = gravity.unwrap_or([0.0, 0.0, -1.0]);
    let axis = (0..3).max_by(|&a, &b| g[a].abs().total_cmp(&g[b].abs())).unwrap_or(2);
    (axis, if g[axis] > 0.0 { -1.0 } else { 1.0 })
}

/// Fluid particles generated in `region`: positions, initial velocities and ids, an id being
/// the particle's index in the whole scene's lattice order (block by block, x fastest), so
/// every rank numbers its part as one rank numbers the whole. The work and memory follow the
/// part: each block's axes are clipped to the region before their product is taken.
pub fn fluid_particles_in(scene: &Scene, region: &Region) -> (Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<u32>) {
    let s = scene.fluid.spacing;
    let (mut pos, mut vel, mut id) = (Vec::new(), Vec::new(), Vec::new());
    let mut first = 0u64;
    for block in &scene.blocks {
        let axes: [Vec<f32>; 3] =
            std::array::from_fn(|a| fluid_axis(block.min[a], block.max[a], s).iter().map(|&c| c as f32).collect());
        let kept: [Vec<usize>; 3] =
            std::array::from_fn(|a| (0..axes[a].len()).filter(|&i| region.holds(a, axes[a][i])).collect());
        let (nx, ny) = (axes[0].len() as u64, axes[1].len() as u64);
        let v = block.velocity.map(|c| c as f32);
        for &k in &kept[2] {
            for &j in &kept[1] {
                for &i in &kept[0] {
                    pos.push([axes[0][i], axes[1][j], axes[2][k]]);
                    vel.push(v);
                    id.push((first + (k as u64 * ny + j as u64) * nx + i as u64) as u32);
                }
            }
        }
        first += axes.iter().map(|a| a.len() as u64).product::<u64>();
    }
    (pos, vel, id)
}

/// Fluid particles: positions and initial velocities, block by block.
pub fn fluid_particles(scene: &Scene) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let (pos, vel, _) = fluid_particles_in(scene, &Region::ALL);
    (pos, vel)
}

/// The fluid's coordinates along each axis (as the f32 positions particles get) with the number
/// of particles at each, block by block (not merged): the lattice's distribution without
/// generating it, for the decomposition's cuts.
pub fn fluid_axis_counts(scene: &Scene) -> [Vec<(f32, u64)>; 3] {
    let s = scene.fluid.spacing;
    let mut out: [Vec<(f32, u64)>; 3] = Default::default();
    for block in &scene.blocks {
        let axes: [Vec<f64>; 3] = std::array::from_fn(|a| fluid_axis(block.min[a], block.max[a], s));
        for (a, counts) in out.iter_mut().enumerate() {
            let others: u64 = (0..3).filter(|&b| b != a).map(|b| axes[b].len() as u64).product();
            counts.extend(axes[a].iter().map(|&c| (c as f32, others)));
        }
    }
    out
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
    boundary_samples_in(scene, &Region::ALL)
}

/// `boundary_samples` of the particles in `region` (a rank's subdomain and its reach).
pub fn boundary_samples_in(scene: &Scene, region: &Region) -> (Vec<[f32; 3]>, Vec<f32>) {
    let (mut pos, mut vol) = (Vec::new(), Vec::new());
    visit_boundary_in(scene, region, |p, v| {
        pos.push(p.map(|c| c as f32));
        vol.push(v as f32);
    });
    (pos, vol)
}

/// Share `rank` of `ranks` of the boundary particle positions: a contiguous range of the
/// boundary lattice order, the shares together every particle once (each rank writes its share
/// of the boundary frame without holding the rest).
pub fn boundary_share(scene: &Scene, rank: usize, ranks: usize) -> Vec<[f32; 3]> {
    let total = count_boundary(scene);
    let bound = |r: usize| (total as u128 * r as u128 / ranks.max(1) as u128) as u64;
    let range = bound(rank)..bound(rank + 1);
    let (mut pos, mut k) = (Vec::with_capacity((range.end - range.start) as usize), 0u64);
    visit_boundary_in(scene, &Region::ALL, |p, _| {
        if range.contains(&k) {
            pos.push(p.map(|c| c as f32));
        }
        k += 1;
    });
    pos
}

/// Number of fluid particles the scene creates.
pub fn count_fluid(scene: &Scene) -> u64 {
    let s = scene.fluid.spacing;
    scene.blocks.iter().map(|b| (0..3).map(|a| fluid_axis(b.min[a], b.max[a], s).len() as u64).product::<u64>()).sum()
}

/// Number of boundary particles the scene creates.
pub fn count_boundary(scene: &Scene) -> u64 {
    count_boundary_in(scene, &Region::ALL)
}

/// Number of boundary particles in `region`.
pub fn count_boundary_in(scene: &Scene, region: &Region) -> u64 {
    let mut n = 0u64;
    visit_boundary_in(scene, region, |_, _| n += 1);
    n
}

/// A solid region that fluid must not enter: an axis-aligned box (sides possibly at infinity)
/// whose faces in `faces` (bit `Face as usize`) touch the fluid. A fluid position inside it is
/// `depth` deep: its distance to the nearest of those faces. The layout is the CUDA
/// `WallBox` of kernels/probes.cu.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct WallBox {
    pub min: [f32; 3],
    pub max: [f32; 3],
    pub faces: u32,
}

impl WallBox {
    /// How deep `x` is inside the box \[m\]; 0 outside. CUDA twin: `wall_depth`.
    pub fn depth(&self, x: [f32; 3]) -> f32 {
        let mut depth = f32::INFINITY;
        for (a, &c) in x.iter().enumerate() {
            if !(self.min[a] < c && c < self.max[a]) {
                return 0.0;
            }
            if self.faces & (1 << (2 * a)) != 0 {
                depth = depth.min(c - self.min[a]);
            }
            if self.faces & (1 << (2 * a + 1)) != 0 {
                depth = depth.min(self.max[a] - c);
            }
        }
        if depth.is_finite() {
            depth
        } else {
            0.0
        }
    }
}

/// The walls of the scene: behind each closed tank face a slab reaching to infinity, as wide as
/// the tank plus the wall layers of the closed faces beside it (edges and corners included; a
/// particle above an open face is above the wall, not in it), and each solid box. A fluid
/// particle deeper than half a spacing in one of them is past the first wall layer: leaked.
pub fn walls(scene: &Scene) -> Vec<WallBox> {
    let thickness = scene.boundary.layers as f64 * scene.fluid.spacing;
    let mut out = Vec::new();
    if let Some(tank) = &scene.boundary.tank {
        let closed = |face: usize| !tank.open[face] && !scene.boundary.periodic[face / 2];
        let span = |a: usize| {
            let lo = if closed(2 * a) { tank.min[a] - thickness } else { tank.min[a] };
            let hi = if closed(2 * a + 1) { tank.max[a] + thickness } else { tank.max[a] };
            match scene.boundary.periodic[a] {
                true => (f32::NEG_INFINITY, f32::INFINITY),
                false => (lo as f32, hi as f32),
            }
        };
        for face in (0..6).filter(|&f| closed(f)) {
            let a = face / 2;
            let mut min: [f32; 3] = std::array::from_fn(|b| span(b).0);
            let mut max: [f32; 3] = std::array::from_fn(|b| span(b).1);
            // The wall faces the fluid with its side opposite to `face`'s direction.
            let faces = if face % 2 == 0 {
                (min[a], max[a]) = (f32::NEG_INFINITY, tank.min[a] as f32);
                1 << (2 * a + 1)
            } else {
                (min[a], max[a]) = (tank.max[a] as f32, f32::INFINITY);
                1 << (2 * a)
            };
            out.push(WallBox { min, max, faces });
        }
    }
    // A solid's face flush with a tank side (on a periodic axis: spanning the period) meets no fluid.
    let tol = 0.01 * scene.fluid.spacing;
    for solid in &scene.boundary.solids {
        let flush = |face: usize| {
            let a = face / 2;
            scene.boundary.tank.as_ref().is_some_and(|t| match face % 2 {
                0 => solid.min[a] <= t.min[a] + tol,
                _ => solid.max[a] >= t.max[a] - tol,
            })
        };
        let faces = (0..6).filter(|&f| !flush(f)).fold(0, |m, f| m | 1 << f);
        out.push(WallBox { min: solid.min.map(|c| c as f32), max: solid.max.map(|c| c as f32), faces });
    }
    out
}

/// The depth of `x` in the deepest of `walls` \[m\], 0 when in none.
pub fn wall_depth(walls: &[WallBox], x: [f32; 3]) -> f32 {
    walls.iter().map(|w| w.depth(x)).fold(0.0, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn up_is_against_the_strongest_gravity_component() {
        assert_eq!(up(None), (2, 1.0), "no gravity: z up");
        assert_eq!(up(Some([0.0, 0.0, 0.0])), (2, 1.0), "zero gravity: z up");
        assert_eq!(up(Some([0.0, -9.81, 0.0])), (1, 1.0));
        assert_eq!(up(Some([9.81, 0.0, -1.0])), (0, -1.0), "gravity along +x: up is -x");
    }

    #[test]
    fn boundary_shares_hold_every_boundary_particle_once_in_order() {
        let scene = crate::scene::load(
            std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../experiments/scenes/dam-break.kdl")),
            &[],
        )
        .expect("scene");
        let all = boundary_particles(&scene);
        assert!(!all.is_empty());
        for ranks in [1, 2, 3, 7] {
            let shares: Vec<Vec<[f32; 3]>> = (0..ranks).map(|r| boundary_share(&scene, r, ranks)).collect();
            assert!(shares.iter().all(|s| !s.is_empty()), "{ranks} ranks: an empty share");
            assert_eq!(shares.concat(), all, "{ranks} ranks");
        }
    }

    /// The dam break's tank (closed but for z+, periodic in y) and a box solid added to it.
    #[test]
    fn wall_depth_is_the_distance_behind_the_nearest_wetted_face() {
        let set = [
            "boundary.solid.min=0.2,0,0".parse().expect("override"),
            "boundary.solid.max=0.25,0.02286,0.03".parse().expect("override"),
        ];
        let scene = crate::scene::load(
            std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../experiments/scenes/dam-break.kdl")),
            &set,
        )
        .expect("scene");
        let walls = walls(&scene);
        let tank = scene.boundary.tank.clone().expect("a tank");
        let (x0, z0, z1) = (tank.min[0] as f32, tank.min[2] as f32, tank.max[2] as f32);
        assert_eq!(walls.len(), 4, "x-, x+, z- and the solid: y is periodic, z+ open");
        let depth = |x: [f32; 3]| wall_depth(&walls, x);
        assert_eq!(depth([0.1, 0.02, 0.05]), 0.0, "in the fluid region");
        assert!((depth([0.1, 0.02, z0 - 0.001]) - 0.001).abs() < 1e-6, "under the floor");
        assert!((depth([0.1, 7.0, z0 - 0.001]) - 0.001).abs() < 1e-6, "under the floor anywhere along periodic y");
        assert!((depth([x0 - 0.002, 0.02, z0 - 0.001]) - 0.002).abs() < 1e-6, "in the corner: the deeper wall");
        assert!((depth([x0 - 0.5, 0.02, 0.05]) - 0.5).abs() < 1e-6, "through the wall and beyond");
        assert_eq!(depth([x0 - 0.002, 0.02, z1 + 0.01]), 0.0, "over the open top, outside the tank: not in a wall");
        assert!((depth([0.205, 0.02, 0.02]) - 0.005).abs() < 1e-6, "in the solid, nearest its x- face");
        assert!((depth([0.225, 0.022, 0.028]) - 0.002).abs() < 1e-6, "nearest its top: y spans the period");
        assert!((depth([0.225, 0.01, 0.001]) - 0.025).abs() < 1e-6, "its bottom stands on the floor: x- or x+");
    }
}
