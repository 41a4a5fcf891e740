//! The GPU's spatial hash (Teschner et al. 2003) over the blocks of `neighbour::BlockHash`.
//!
//! A block's cell is its row-major index over the scene's initial region (the blocks that hold a
//! fluid or boundary particle at the start, one block of margin), wrapped modulo a power-of-two
//! table size. Inside the region, z-neighbours are adjacent cells, so a column of three blocks is
//! one particle range; outside it (a particle flung far away) blocks share cells with others, which
//! only adds candidates (every pair is distance-tested), so there is no predefined region and the
//! memory stays bounded by the particle count. The table size is chosen so that the 27 neighbour
//! blocks of any block, anywhere, have distinct cells: no range is walked twice.

use crate::neighbour::BlockHash;

/// One periodic axis, as `neighbour::BlockHash` builds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodicAxis {
    pub min: f32,
    pub period: f32,
    pub blocks: i32,
    pub inv_block: f32,
}

impl PeriodicAxis {
    /// The same arithmetic as `BlockHash::new`.
    pub fn new(min: f32, max: f32, support: f32) -> Self {
        let period = max - min;
        let blocks = ((period / support).floor() as i64).max(3);
        PeriodicAxis { min, period, blocks: blocks as i32, inv_block: blocks as f32 / period }
    }
}

/// Cell indexing of blocks (CUDA twin: `cell_index` in kernels/common.cuh).
#[derive(Debug, Clone, PartialEq)]
pub struct CellGrid {
    /// Block coordinates of the region's lower corner (0 on periodic axes).
    pub origin: [i32; 3],
    /// Region size in blocks.
    pub dims: [u32; 3],
    pub stride_x: u32,
    pub stride_y: u32,
    pub periodic: [Option<PeriodicAxis>; 3],
}

impl CellGrid {
    /// The region around `points` (fluid and boundary positions, wrapped).
    pub fn new(hash: &BlockHash, periodic: [Option<PeriodicAxis>; 3], points: &[[f32; 3]]) -> Self {
        let mut lo = [i64::MAX; 3];
        let mut hi = [i64::MIN; 3];
        for p in points.iter().filter(|p| p.iter().all(|c| c.is_finite())) {
            let c = hash.coords(*p);
            for a in 0..3 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a]);
            }
        }
        let mut origin = [0i32; 3];
        let mut dims = [1u32; 3];
        for a in 0..3 {
            if let Some(ax) = periodic[a] {
                dims[a] = ax.blocks as u32;
            } else if lo[a] <= hi[a] {
                let l = (lo[a] - 1).clamp(i32::MIN as i64, i32::MAX as i64);
                let h = (hi[a] + 1).clamp(i32::MIN as i64, i32::MAX as i64);
                origin[a] = l as i32;
                dims[a] = (h - l + 1).clamp(1, u32::MAX as i64) as u32;
            }
        }
        CellGrid { origin, dims, stride_x: dims[1].wrapping_mul(dims[2]), stride_y: dims[2], periodic }
    }

    /// Blocks in the region.
    pub fn region_blocks(&self) -> u64 {
        self.dims.iter().map(|&d| d as u64).product()
    }

    /// The cell of block coordinates `c` in a table of `mask + 1` cells (CUDA twin: `cell_index`).
    pub fn cell(&self, c: [u32; 3], mask: u32) -> u32 {
        let o = self.origin.map(|v| v as u32);
        (c[0].wrapping_sub(o[0]).wrapping_mul(self.stride_x))
            .wrapping_add(c[1].wrapping_sub(o[1]).wrapping_mul(self.stride_y))
            .wrapping_add(c[2].wrapping_sub(o[2]))
            & mask
    }

    /// Whether, in a table of `mask + 1` cells, the 27 neighbour blocks of every block have
    /// distinct cells. Two neighbours of one block differ by d in [-2, 2] blocks per axis, or, on
    /// a periodic axis where exactly one of them wrapped (so d != 0), by d +- blocks; the cell
    /// difference is linear in these, so checking every such difference covers every block.
    pub fn neighbours_distinct(&self, mask: u32) -> bool {
        let options = |a: usize| -> Vec<i64> {
            let mut v: Vec<i64> = (-2..=2).collect();
            if let Some(ax) = self.periodic[a] {
                let b = ax.blocks as i64;
                v.extend([-2i64, -1, 1, 2].into_iter().flat_map(|d| [d + b, d - b]));
            }
            v
        };
        let (xs, ys, zs) = (options(0), options(1), options(2));
        for &dx in &xs {
            for &dy in &ys {
                for &dz in &zs {
                    let non_zero = dx != 0 || dy != 0 || dz != 0;
                    let diff = (dx as u32)
                        .wrapping_mul(self.stride_x)
                        .wrapping_add((dy as u32).wrapping_mul(self.stride_y))
                        .wrapping_add(dz as u32);
                    if non_zero && diff & mask == 0 {
                        return false;
                    }
                }
            }
        }
        true
    }

    /// The table mask for `particles` particles: the region's block count rounded up to a power
    /// of two, at most the largest power of two <= max(particles, 1024) (so at most 4 bytes per
    /// particle), doubled until neighbour cells are distinct.
    pub fn table_mask(&self, particles: usize) -> u32 {
        let cap = (particles.max(1024) as u64).min(1 << 31);
        let cap_pow2 = 1u64 << (63 - cap.leading_zeros());
        let mut size = self.region_blocks().next_power_of_two().clamp(64, cap_pow2.max(64));
        while size < (1 << 31) && !self.neighbours_distinct((size - 1) as u32) {
            size *= 2;
        }
        (size - 1) as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Host twin of kernels/common.cuh `neighbour_coord`.
    fn neighbour_coord(g: &CellGrid, c: i32, d: i32, axis: usize) -> (u32, f32) {
        if let Some(ax) = g.periodic[axis] {
            let n = c + d;
            if n < 0 {
                return ((n + ax.blocks) as u32, -ax.period);
            } else if n >= ax.blocks {
                return ((n - ax.blocks) as u32, ax.period);
            }
            return (n as u32, 0.0);
        }
        ((c as u32).wrapping_add(d as u32), 0.0)
    }

    /// Host twin of kernels/common.cuh `block_coord`.
    fn block_coord(g: &CellGrid, v: f32, axis: usize, inv_cell: f32) -> i32 {
        match g.periodic[axis] {
            Some(ax) => (((v - ax.min) * ax.inv_block).floor() as i32).clamp(0, ax.blocks - 1),
            None => (v * inv_cell).floor() as i32,
        }
    }

    /// Host twin of kernels/common.cuh `for_each_range`.
    fn for_each_range(
        g: &CellGrid,
        mask: u32,
        start: &[u32],
        x: [f32; 3],
        c: [i32; 3],
        mut f: impl FnMut([f32; 3], u32, u32),
    ) {
        for dx in -1..=1 {
            let (nx, sx) = neighbour_coord(g, c[0], dx, 0);
            for dy in -1..=1 {
                let (ny, sy) = neighbour_coord(g, c[1], dy, 1);
                let cell0 = g.cell([nx, ny, (c[2] as u32).wrapping_sub(1)], mask);
                let z_wraps = g.periodic[2].is_some_and(|ax| c[2] == 0 || c[2] == ax.blocks - 1);
                let consecutive = cell0 + 2 <= mask && !z_wraps;
                for k in 0..if consecutive { 1 } else { 3 } {
                    let (b, e, sz) = if consecutive {
                        (start[cell0 as usize], start[cell0 as usize + 3], 0.0)
                    } else {
                        let (nz, sz) = neighbour_coord(g, c[2], k - 1, 2);
                        let cell = g.cell([nx, ny, nz], mask) as usize;
                        (start[cell], start[cell + 1], sz)
                    };
                    if e > b {
                        f([x[0] - sx, x[1] - sy, x[2] - sz], b, e);
                    }
                }
            }
        }
    }

    /// The GPU algorithm on the host (counting sort by cell, then the range walk) against brute
    /// force with periodic images: the same neighbour count for every particle.
    #[test]
    fn the_cell_walk_finds_exactly_the_neighbours_of_brute_force() {
        let support = 0.1f32;
        let mut seed = 12345u64;
        let mut rnd = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        for periodic in
            [[None, None, None], [Some((0.0f32, 0.5f32)), None, None], [None, Some((0.0, 0.35)), Some((-0.1, 0.4))]]
        {
            let hash = BlockHash::new(support, periodic);
            let axes = periodic.map(|p| p.map(|(lo, hi)| PeriodicAxis::new(lo, hi, support)));
            let mut pos: Vec<[f32; 3]> = (0..600).map(|_| [rnd() * 0.5, rnd() * 0.35, rnd() * 0.4 - 0.1]).collect();
            pos.push(pos[7]);
            pos.push(pos[7]);
            pos.push([1.0e5, 0.05, 0.05]);
            pos.push([-3.0e4, 2.0e4, 0.0]);
            for p in &mut pos {
                hash.wrap(p);
            }
            let g = CellGrid::new(&hash, axes, &pos[..600]);
            let inv_cell = 1.0 / support;
            for n_table in [pos.len(), 16, 70_000] {
                let mask = g.table_mask(n_table);
                let coords: Vec<[i32; 3]> =
                    pos.iter().map(|p| std::array::from_fn(|a| block_coord(&g, p[a], a, inv_cell))).collect();
                let cells: Vec<usize> = coords.iter().map(|c| g.cell(c.map(|v| v as u32), mask) as usize).collect();
                let mut start = vec![0u32; mask as usize + 2];
                for &c in &cells {
                    start[c] += 1;
                }
                let mut acc = 0;
                for s in start.iter_mut() {
                    let count = *s;
                    *s = acc;
                    acc += count;
                }
                let mut fill = start.clone();
                let mut sorted = vec![0usize; pos.len()];
                for (i, &c) in cells.iter().enumerate() {
                    sorted[fill[c] as usize] = i;
                    fill[c] += 1;
                }
                let spos: Vec<[f32; 3]> = sorted.iter().map(|&i| pos[i]).collect();
                let h2 = support * support;
                for (k, &i) in sorted.iter().enumerate() {
                    let mut walked = 0;
                    for_each_range(&g, mask, &start, spos[k], coords[i], |q, b, e| {
                        for p in &spos[b as usize..e as usize] {
                            let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                            walked += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < h2) as usize;
                        }
                    });
                    let mut brute = 0;
                    for p in &pos {
                        let images = |a: usize| -> Vec<f32> {
                            match axes[a] {
                                Some(ax) => vec![-ax.period, 0.0, ax.period],
                                None => vec![0.0],
                            }
                        };
                        for sx in images(0) {
                            for sy in images(1) {
                                for sz in images(2) {
                                    let q = [pos[i][0] - sx, pos[i][1] - sy, pos[i][2] - sz];
                                    let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                                    brute += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < h2) as usize;
                                }
                            }
                        }
                    }
                    assert_eq!(
                        walked,
                        brute,
                        "particle {i} at {:?}, periodic {periodic:?}, table {}",
                        pos[i],
                        mask + 1
                    );
                }
            }
        }
    }

    fn grid(points: &[[f32; 3]], support: f32, periodic: [Option<(f32, f32)>; 3]) -> CellGrid {
        let hash = BlockHash::new(support, periodic);
        let axes = periodic.map(|p| p.map(|(lo, hi)| PeriodicAxis::new(lo, hi, support)));
        CellGrid::new(&hash, axes, points)
    }

    #[test]
    fn neighbour_cells_are_distinct_everywhere_for_the_chosen_table() {
        let pts: Vec<[f32; 3]> =
            (0..1000).map(|i| [(i % 10) as f32 * 0.1, ((i / 10) % 10) as f32 * 0.1, (i / 100) as f32 * 0.1]).collect();
        for periodic in
            [[None, None, None], [Some((0.0, 1.0)), None, None], [Some((0.0, 1.0)), Some((0.0, 1.0)), Some((0.0, 1.0))]]
        {
            let g = grid(&pts, 0.1, periodic);
            for n in [1usize, 10, 1000, 100_000] {
                let mask = g.table_mask(n);
                assert!(g.neighbours_distinct(mask));
                // Brute force around blocks inside, at the edge of and far outside the region.
                for base in [[0i64, 0, 0], [9, 9, 9], [5, -3, 1_000_000], [-7_000_000, 2, 3]] {
                    let mut cells = Vec::new();
                    for dx in -1..=1 {
                        for dy in -1..=1 {
                            for dz in -1..=1 {
                                let mut c = [base[0] + dx, base[1] + dy, base[2] + dz];
                                for (c, axis) in c.iter_mut().zip(&g.periodic) {
                                    if let Some(ax) = axis {
                                        *c = c.rem_euclid(ax.blocks as i64);
                                    }
                                }
                                cells.push(g.cell(c.map(|v| v as u32), mask));
                            }
                        }
                    }
                    cells.sort_unstable();
                    cells.dedup();
                    assert_eq!(cells.len(), 27, "periodic {periodic:?}, n {n}, base {base:?}");
                }
            }
        }
    }

    #[test]
    fn the_table_never_exceeds_the_particle_count_when_the_region_is_large() {
        let pts = [[0.0f32, 0.0, 0.0], [100.0, 100.0, 100.0]];
        let g = grid(&pts, 0.1, [None, None, None]);
        assert!(g.region_blocks() > 1 << 29);
        assert!(g.table_mask(2) < 4096);
    }
}
