//! The density volume: the SPH density rho(x) = sum_j m W(|x - x_j|) (seed report eq. 9) on a
//! grid of nodes, sampled by trilinear interpolation, with the gradient by central differences
//! and bricks of 8^3 cells that keep the least and largest node value for empty-space skipping.
//!
//! Nodes sit on one lattice of all space, node g at g voxel (g an integer vector), so the volumes
//! of several ranks share their nodes. A node's value is the sum over the particles in the
//! order of their positions (z, then y, then x): a rank that holds every particle within the
//! support of a node gets the bits a single rank gets.

use rayon::prelude::*;

use super::vec3::V3;
use super::RenderError;
use crate::physics::kernels::SmoothingKernel;
use crate::scene::geometry::Region;

/// Cells per brick edge.
const BRICK: usize = 8;
/// Node planes per parallel slab of the scatter.
const SLAB: usize = 4;
/// The most nodes of one rank's volume (4 GiB of f32).
pub const MAX_NODES: u64 = 1 << 30;

/// Densities on a box of lattice nodes \[kg/m^3\].
pub struct Volume {
    /// Lattice index of the first node on each axis.
    first: [i64; 3],
    /// Nodes per axis (>= 2).
    dims: [usize; 3],
    voxel: f32,
    inv_voxel: f32,
    /// x fastest.
    values: Vec<f32>,
    /// Bricks per axis.
    bricks: [usize; 3],
    /// Least and largest value of the nodes of each brick's cells.
    brick_range: Vec<(f32, f32)>,
}

/// The lattice nodes covering `bounds` with spacing `voxel` (first index and count per axis).
pub fn lattice(bounds: &Region, voxel: f32) -> ([i64; 3], [usize; 3]) {
    let v = voxel as f64;
    let first: [i64; 3] = std::array::from_fn(|a| (bounds.min[a] / v).floor() as i64);
    let dims = std::array::from_fn(|a| (((bounds.max[a] / v).ceil() as i64 - first[a]).max(1) + 1) as usize);
    (first, dims)
}

/// Bricks per axis of a volume with `dims` nodes per axis.
pub fn bricks(dims: [usize; 3]) -> [usize; 3] {
    dims.map(|d| (d - 1).div_ceil(BRICK))
}

impl Volume {
    /// The density of `positions` (each of mass `mass`) at the nodes covering `bounds`.
    pub fn build<K: SmoothingKernel>(
        positions: &[V3],
        mass: f32,
        kernel: K,
        voxel: f32,
        bounds: &Region,
    ) -> Result<Volume, RenderError> {
        let (first, dims) = lattice(bounds, voxel);
        let nodes = dims.iter().map(|&d| d as u64).product::<u64>();
        if nodes > MAX_NODES {
            return Err(RenderError::VolumeTooLarge { nodes, voxel: voxel as f64 });
        }
        let mut sorted: Vec<V3> = positions.to_vec();
        sorted
            .par_sort_unstable_by(|a, b| a[2].total_cmp(&b[2]).then(a[1].total_cmp(&b[1])).then(a[0].total_cmp(&b[0])));
        let h = kernel.support();
        let h2 = h * h;
        let at = |g: i64| g as f32 * voxel;
        let plane = dims[0] * dims[1];
        let mut values = vec![0.0f32; plane * dims[2]];
        values.par_chunks_mut(plane * SLAB).enumerate().for_each(|(s, chunk)| {
            let z0 = s * SLAB;
            let z1 = z0 + chunk.len() / plane;
            let (lo, hi) = (at(first[2] + z0 as i64) - h, at(first[2] + z1 as i64 - 1) + h);
            let begin = sorted.partition_point(|p| p[2] < lo);
            let end = sorted.partition_point(|p| p[2] <= hi);
            for p in &sorted[begin..end] {
                let range = |a: usize, from: usize, to: usize| {
                    // One node wider than the support on each side; the r2 test decides.
                    let lo = ((p[a] - h) / voxel).floor() as i64 - first[a];
                    let hi = ((p[a] + h) / voxel).ceil() as i64 - first[a];
                    (lo.max(from as i64), hi.min(to as i64 - 1))
                };
                let (x0, x1) = range(0, 0, dims[0]);
                let (y0, y1) = range(1, 0, dims[1]);
                let (zl, zh) = range(2, z0, z1);
                for z in zl..=zh {
                    let dz = at(first[2] + z) - p[2];
                    for y in y0..=y1 {
                        let dy = at(first[1] + y) - p[1];
                        let row = (z as usize - z0) * plane + y as usize * dims[0];
                        for x in x0..=x1 {
                            let dx = at(first[0] + x) - p[0];
                            let r2 = dx * dx + dy * dy + dz * dz;
                            if r2 < h2 {
                                chunk[row + x as usize] += kernel.w(r2);
                            }
                        }
                    }
                }
            }
            chunk.iter_mut().for_each(|v| *v *= mass);
        });
        let bricks = bricks(dims);
        let brick_range = (0..bricks.iter().product::<usize>())
            .into_par_iter()
            .map(|b| {
                let c = [b % bricks[0], (b / bricks[0]) % bricks[1], b / (bricks[0] * bricks[1])];
                let span = |a: usize| c[a] * BRICK..=((c[a] + 1) * BRICK).min(dims[a] - 1);
                let mut range = (f32::INFINITY, f32::NEG_INFINITY);
                for z in span(2) {
                    for y in span(1) {
                        for x in span(0) {
                            let v = values[(z * dims[1] + y) * dims[0] + x];
                            range = (range.0.min(v), range.1.max(v));
                        }
                    }
                }
                range
            })
            .collect();
        Ok(Volume { first, dims, voxel, inv_voxel: 1.0 / voxel, values, bricks, brick_range })
    }

    pub fn voxel(&self) -> f32 {
        self.voxel
    }

    /// The node value at local index `i` (0 outside the volume).
    #[inline(always)]
    fn node(&self, i: [i64; 3]) -> f32 {
        if (0..3).all(|a| i[a] >= 0 && (i[a] as usize) < self.dims[a]) {
            self.values[(i[2] as usize * self.dims[1] + i[1] as usize) * self.dims[0] + i[0] as usize]
        } else {
            0.0
        }
    }

    /// The cell of `p` (local index of its lower node) and the position within it.
    #[inline(always)]
    fn cell(&self, p: V3) -> ([i64; 3], V3) {
        let u = p.map(|c| c * self.inv_voxel);
        let g = u.map(|c| c.floor());
        (std::array::from_fn(|a| g[a] as i64 - self.first[a]), std::array::from_fn(|a| u[a] - g[a]))
    }

    /// The trilinear interpolation of the node values at `p` \[kg/m^3\].
    #[inline]
    pub fn sample(&self, p: V3) -> f32 {
        let (c, f) = self.cell(p);
        let n = |dx: i64, dy: i64, dz: i64| self.node([c[0] + dx, c[1] + dy, c[2] + dz]);
        let lerp = |a: f32, b: f32, s: f32| a + (b - a) * s;
        let x00 = lerp(n(0, 0, 0), n(1, 0, 0), f[0]);
        let x10 = lerp(n(0, 1, 0), n(1, 1, 0), f[0]);
        let x01 = lerp(n(0, 0, 1), n(1, 0, 1), f[0]);
        let x11 = lerp(n(0, 1, 1), n(1, 1, 1), f[0]);
        lerp(lerp(x00, x10, f[1]), lerp(x01, x11, f[1]), f[2])
    }

    /// The density gradient at `p` by central differences one voxel apart \[kg/m^4\].
    pub fn gradient(&self, p: V3) -> V3 {
        let v = self.voxel;
        std::array::from_fn(|a| {
            let (mut lo, mut hi) = (p, p);
            lo[a] -= v;
            hi[a] += v;
            (self.sample(hi) - self.sample(lo)) / (2.0 * v)
        })
    }

    /// The brick holding `p`: its index and the least and largest node value of its cells
    /// (which bound every sample in it); `None` outside the volume's cells.
    #[inline]
    pub fn brick(&self, p: V3) -> Option<(usize, f32, f32)> {
        let (c, _) = self.cell(p);
        if !(0..3).all(|a| c[a] >= 0 && (c[a] as usize) + 1 < self.dims[a]) {
            return None;
        }
        let b: [usize; 3] = std::array::from_fn(|a| c[a] as usize / BRICK);
        let index = b[0] + self.bricks[0] * (b[1] + self.bricks[1] * b[2]);
        let (lo, hi) = self.brick_range[index];
        Some((index, lo, hi))
    }

    /// The world box of brick `index` \[m\].
    pub fn brick_box(&self, index: usize) -> (V3, V3) {
        let b = [
            index % self.bricks[0],
            (index / self.bricks[0]) % self.bricks[1],
            index / (self.bricks[0] * self.bricks[1]),
        ];
        let lo: V3 = std::array::from_fn(|a| (self.first[a] + (b[a] * BRICK) as i64) as f32 * self.voxel);
        let hi: V3 = std::array::from_fn(|a| (self.first[a] + ((b[a] + 1) * BRICK) as i64) as f32 * self.voxel);
        (lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::kernels::Muller2003;

    #[test]
    fn a_lattice_block_has_the_rest_density_inside_and_none_outside() {
        let s = 0.1f32;
        let kernel = Muller2003::new(1.74 * s);
        let mass = 1000.0 * s * s * s;
        let positions: Vec<V3> = (0..20 * 20 * 20)
            .map(|i| [(i % 20) as f32 * s, ((i / 20) % 20) as f32 * s, (i / 400) as f32 * s])
            .collect();
        let bounds = Region { min: [-0.5; 3], max: [2.5; 3] };
        let v = Volume::build(&positions, mass, kernel, 0.05, &bounds).expect("small volume");
        let centre = v.sample([0.95, 0.95, 0.95]);
        assert!((centre - 1000.0).abs() < 100.0, "centre density {centre}");
        assert_eq!(v.sample([2.3, 0.9, 0.9]), 0.0);
        let g = v.gradient([1.9 + 0.05, 0.95, 0.95]);
        assert!(g[0] < 0.0 && g[1].abs() < 0.1 * g[0].abs(), "gradient {g:?} points into the fluid");
    }

    #[test]
    fn the_node_values_do_not_depend_on_the_particle_order_or_the_extra_particles() {
        let kernel = Muller2003::new(0.2);
        let positions: Vec<V3> =
            (0..500).map(|i| [(i as f32 * 0.37).sin(), (i as f32 * 0.91).cos(), (i % 7) as f32 * 0.1]).collect();
        let bounds = Region { min: [-0.3, -0.3, 0.0], max: [0.3, 0.3, 0.3] };
        let all = Volume::build(&positions, 1.0, kernel, 0.03, &bounds).expect("volume");
        let near: Vec<V3> = positions
            .iter()
            .rev()
            .filter(|p| bounds.grown(0.25).covers(&Region { min: p.map(f64::from), max: p.map(f64::from) }))
            .copied()
            .collect();
        let some = Volume::build(&near, 1.0, kernel, 0.03, &bounds).expect("volume");
        assert!(near.len() < positions.len());
        assert_eq!(all.values, some.values);
    }
}
