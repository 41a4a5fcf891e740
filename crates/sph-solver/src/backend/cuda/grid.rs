//! The GPU's spatial hash (Teschner et al. 2003) over the blocks of a `neighbour::BlockHash` whose
//! blocks are `1 / span` of the support radius (`Specialisation::cell_size`).
//!
//! A block's cell is its row-major index over the scene's initial region (the blocks that hold a
//! fluid or boundary particle at the start, `span` blocks of margin), wrapped modulo a power-of-two
//! table size. Inside the region, z-neighbours are adjacent cells, so a column of blocks is one
//! particle range; outside it (a particle flung far away) blocks share cells with others, which
//! only adds candidates (every pair is distance-tested), so there is no predefined region and the
//! memory stays bounded by the particle count. The table size is chosen so that the
//! (2 span + 1)^3 neighbour blocks of any block, anywhere, have distinct cells: no range is walked
//! twice.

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

/// The radius the cell walk prunes with for cells of edge `cell`: the support plus 1/32 cell
/// (`Specialisation::search_radius2` gives the kernels its square).
pub fn search_radius(support: f32, cell: f32) -> f32 {
    support + cell / 32.0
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
    /// Neighbours lie within `span` blocks on each axis.
    pub span: u32,
}

impl CellGrid {
    /// The region around `points` (fluid and boundary positions, wrapped), for neighbours within
    /// `span` blocks.
    pub fn new(hash: &BlockHash, periodic: [Option<PeriodicAxis>; 3], points: &[[f32; 3]], span: u32) -> Self {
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
                let l = (lo[a] - span as i64).clamp(i32::MIN as i64, i32::MAX as i64);
                let h = (hi[a] + span as i64).clamp(i32::MIN as i64, i32::MAX as i64);
                origin[a] = l as i32;
                dims[a] = (h - l + 1).clamp(1, u32::MAX as i64) as u32;
            }
        }
        CellGrid { origin, dims, stride_x: dims[1].wrapping_mul(dims[2]), stride_y: dims[2], periodic, span }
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

    /// Whether, in a table of `mask + 1` cells, the (2 span + 1)^3 neighbour blocks of every
    /// block have distinct cells. Two neighbours of one block differ by d in [-2 span, 2 span]
    /// blocks per axis, or, on a periodic axis where exactly one of them wrapped (so d != 0), by
    /// d +- blocks; the cell difference is linear in these, so checking every such difference
    /// covers every block.
    pub fn neighbours_distinct(&self, mask: u32) -> bool {
        let reach = 2 * self.span as i64;
        let options = |a: usize| -> Vec<i64> {
            let mut v: Vec<i64> = (-reach..=reach).collect();
            if let Some(ax) = self.periodic[a] {
                let b = ax.blocks as i64;
                v.extend((-reach..=reach).filter(|&d| d != 0).flat_map(|d| [d + b, d - b]));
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
    /// of two, at most the largest power of two <= 2 max(particles, 1024) (so at most 8 bytes per
    /// particle; a table smaller than the region folds occupied blocks onto each other, whose
    /// particles then become candidates of both), doubled until neighbour cells are distinct.
    pub fn table_mask(&self, particles: usize) -> u32 {
        let cap = (2 * particles.max(1024) as u64).min(1 << 31);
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

    /// Host twin of kernels/common.cuh `locate` on one axis: (cell, fraction in it, cell edge).
    fn locate(g: &CellGrid, v: f32, axis: usize, cell: f32) -> (i32, f32, f32) {
        let (t, size) = match g.periodic[axis] {
            Some(ax) => ((v - ax.min) * ax.inv_block, ax.period / ax.blocks as f32),
            None => (v * (1.0 / cell), cell),
        };
        let mut c = t.floor() as i32;
        if let Some(ax) = g.periodic[axis] {
            c = c.clamp(0, ax.blocks - 1);
        }
        (c, (t - c as f32).clamp(0.0, 1.0), size)
    }

    /// Host twin of kernels/common.cuh `gap`.
    fn gap(frac: f32, d: i32, size: f32) -> f32 {
        match d.signum() {
            1 => (d as f32 - frac) * size,
            -1 => (frac - (d + 1) as f32) * size,
            _ => 0.0,
        }
    }

    /// Host twin of kernels/common.cuh `for_each_range` (cells of `cell`, pruning radius^2
    /// `search2`).
    fn for_each_range(
        g: &CellGrid,
        mask: u32,
        start: &[u32],
        x: [f32; 3],
        (cell, search2): (f32, f32),
        mut f: impl FnMut([f32; 3], u32, u32),
    ) {
        let at: [(i32, f32, f32); 3] = std::array::from_fn(|a| locate(g, x[a], a, cell));
        let (c, span) = (at.map(|a| a.0), g.span as i32);
        for dx in -span..=span {
            let gx = gap(at[0].1, dx, at[0].2);
            let rest_x = search2 - gx * gx;
            if rest_x < 0.0 {
                continue;
            }
            let (nx, sx) = neighbour_coord(g, c[0], dx, 0);
            for dy in -span..=span {
                let gy = gap(at[1].1, dy, at[1].2);
                let rest = rest_x - gy * gy;
                if rest < 0.0 {
                    continue;
                }
                let (ny, sy) = neighbour_coord(g, c[1], dy, 1);
                let reach = rest.sqrt() / at[2].2;
                let lo = ((at[2].1 - reach).floor() as i32).max(-span);
                let hi = ((at[2].1 + reach).floor() as i32).min(span);
                let cells = (hi - lo + 1) as u32;
                let cell0 = g.cell([nx, ny, (c[2] + lo) as u32], mask);
                let z_wraps = g.periodic[2].is_some_and(|ax| c[2] + lo < 0 || c[2] + hi >= ax.blocks);
                let consecutive = cell0 + cells - 1 <= mask && !z_wraps;
                for k in 0..if consecutive { 1 } else { cells } {
                    let (b, e, sz) = if consecutive {
                        (start[cell0 as usize], start[(cell0 + cells) as usize], 0.0)
                    } else {
                        let (nz, sz) = neighbour_coord(g, c[2], lo + k as i32, 2);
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

    /// The GPU algorithm on the host (counting sort by cell, then the pruned range walk) against
    /// brute force with periodic images, for every cell span: the same neighbours for every
    /// particle, none visited twice, and, in a table without collisions, fewer candidates with
    /// smaller cells.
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
            let mut pos: Vec<[f32; 3]> = (0..600).map(|_| [rnd() * 0.5, rnd() * 0.35, rnd() * 0.4 - 0.1]).collect();
            pos.push(pos[7]);
            pos.push(pos[7]);
            pos.push([1.0e5, 0.05, 0.05]);
            pos.push([-3.0e4, 2.0e4, 0.0]);
            let hash = BlockHash::new(support, periodic);
            for p in &mut pos {
                hash.wrap(p);
            }
            let mut candidates = Vec::new();
            for span in [1u32, 2, 3] {
                let cell = support / span as f32;
                let search = search_radius(support, cell);
                let hash = BlockHash::new(cell, periodic);
                let axes = periodic.map(|p| p.map(|(lo, hi)| PeriodicAxis::new(lo, hi, cell)));
                let g = CellGrid::new(&hash, axes, &pos[..600], span);
                let mut walked_total = 0;
                for n_table in [pos.len(), 16, 70_000] {
                    let mask = g.table_mask(n_table);
                    let cells: Vec<usize> =
                        pos.iter().map(|p| g.cell(hash.coords(*p).map(|v| v as u32), mask) as usize).collect();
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
                        let mut found = Vec::new();
                        for_each_range(&g, mask, &start, spos[k], (cell, search * search), |q, b, e| {
                            for (j, p) in spos.iter().enumerate().take(e as usize).skip(b as usize) {
                                walked_total += (n_table == 70_000) as usize;
                                let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < h2 {
                                    found.push((j, q.map(f32::to_bits)));
                                }
                            }
                        });
                        let walked = found.len();
                        found.sort_unstable();
                        found.dedup();
                        assert_eq!(found.len(), walked, "particle {i}: a neighbour visited twice (span {span})");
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
                            "particle {i} at {:?}, periodic {periodic:?}, span {span}, table {}",
                            pos[i],
                            mask + 1
                        );
                    }
                }
                candidates.push(walked_total);
            }
            assert!(
                candidates.windows(2).all(|w| w[1] < w[0]),
                "candidates per span 1, 2, 3: {candidates:?} (periodic {periodic:?})"
            );
        }
    }

    fn grid(points: &[[f32; 3]], cell: f32, periodic: [Option<(f32, f32)>; 3], span: u32) -> CellGrid {
        let hash = BlockHash::new(cell, periodic);
        let axes = periodic.map(|p| p.map(|(lo, hi)| PeriodicAxis::new(lo, hi, cell)));
        CellGrid::new(&hash, axes, points, span)
    }

    #[test]
    fn neighbour_cells_are_distinct_everywhere_for_the_chosen_table() {
        let pts: Vec<[f32; 3]> =
            (0..1000).map(|i| [(i % 10) as f32 * 0.1, ((i / 10) % 10) as f32 * 0.1, (i / 100) as f32 * 0.1]).collect();
        for periodic in
            [[None, None, None], [Some((0.0, 1.0)), None, None], [Some((0.0, 1.0)), Some((0.0, 1.0)), Some((0.0, 1.0))]]
        {
            for span in [1u32, 2, 3] {
                let g = grid(&pts, 0.1 / span as f32, periodic, span);
                let s = span as i64;
                for n in [1usize, 10, 1000, 100_000] {
                    let mask = g.table_mask(n);
                    assert!(g.neighbours_distinct(mask));
                    // Brute force around blocks inside, at the edge of and far outside the region.
                    for base in [[0i64, 0, 0], [9, 9, 9], [5, -3, 1_000_000], [-7_000_000, 2, 3]] {
                        let mut cells = Vec::new();
                        for dx in -s..=s {
                            for dy in -s..=s {
                                for dz in -s..=s {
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
                        let expected = (2 * s + 1).pow(3) as usize;
                        assert_eq!(cells.len(), expected, "periodic {periodic:?}, span {span}, n {n}, base {base:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_table_never_exceeds_the_particle_count_when_the_region_is_large() {
        let pts = [[0.0f32, 0.0, 0.0], [100.0, 100.0, 100.0]];
        let g = grid(&pts, 0.1, [None, None, None], 1);
        assert!(g.region_blocks() > 1 << 29);
        assert!(g.table_mask(2) < 2 * 2048);
        assert!(g.table_mask(3_000_000) < 2 * 3_000_000);
    }
}
