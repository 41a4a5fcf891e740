//! The exclusive prefix sum of the cell tables (kernels/scan.cu): tiles of `SCAN_TILE` counters,
//! their sums scanned level by level, added back.

use super::*;

/// Elements per scan tile (CUDA twin: `SPH_SCAN_TILE` in kernels/scan.cu).
pub(super) const SCAN_TILE: usize = BLOCK as usize * 8;

/// The tile sums of each level of the prefix sum of `len` counters.
pub(super) struct Scan {
    pub(super) lens: Vec<usize>,
    pub(super) sums: Vec<CudaSlice<u32>>,
}

/// Which cell table a scan runs on.
#[derive(Debug, Clone, Copy)]
pub(super) enum Table {
    Fluid,
    /// The ghosts and arrivals of an overlapped step.
    Second,
    Boundary,
}

impl Scan {
    /// Tile-sum buffers for tables of up to `len` counters.
    pub(super) fn new(alloc: &mut Allocator, len: usize) -> Result<Self, CudaError> {
        let mut lens = Vec::new();
        let mut sums = Vec::new();
        let mut l = len;
        loop {
            let tiles = l.div_ceil(SCAN_TILE);
            lens.push(tiles);
            sums.push(alloc.zeros::<u32>("scan tile sums", tiles)?);
            if tiles <= 1 {
                break;
            }
            l = tiles;
        }
        Ok(Scan { lens, sums })
    }

    /// Levels of tiles for a table of `len` counters (at most the levels allocated).
    pub(super) fn levels_for(&self, len: usize) -> usize {
        let mut levels = 0;
        let mut l = len;
        loop {
            levels += 1;
            let tiles = l.div_ceil(SCAN_TILE);
            if tiles <= 1 || levels == self.lens.len() {
                return levels;
            }
            l = tiles;
        }
    }
}

impl CudaSolver {
    /// Exclusive prefix sum of a cell table, in place.
    pub(super) fn run_scan(&mut self, table: Table, len: usize) -> Result<(), CudaError> {
        let data = match table {
            Table::Fluid => &mut self.cells,
            Table::Second => &mut self.second,
            Table::Boundary => &mut self.boundary_cells,
        };
        let levels = self.scan.levels_for(len);
        let mut lens = vec![len];
        for k in 0..levels {
            lens.push(lens[k].div_ceil(SCAN_TILE));
        }
        for k in 0..levels {
            let (len_k, tiles) = (lens[k] as u32, lens[k + 1] as u32);
            let (input, sums) = level(data, &mut self.scan.sums, k);
            let mut l = Launch::new(&self.stream, &self.functions);
            let args = ScanTilesArgs { data: l.write(input), len: len_k, tile_sums: l.write(sums) };
            // SAFETY: `input` holds len_k counters, sums[k] one total per tile (Scan::new sized
            // every level for the longest table).
            launch!(self, l, config(tiles), &(), args);
        }
        for k in (0..levels.saturating_sub(1)).rev() {
            let (len_k, tiles) = (lens[k] as u32, lens[k + 1] as u32);
            let (input, sums) = level(data, &mut self.scan.sums, k);
            let mut l = Launch::new(&self.stream, &self.functions);
            let args = ScanAddArgs { data: l.write(input), len: len_k, tile_offsets: l.read(sums) };
            // SAFETY: as for scan_tiles; sums[k] now holds the exclusive offsets of the tiles of
            // `input`.
            launch!(self, l, config(tiles), &(), args);
        }
        Ok(())
    }
}

/// The counters of scan level `k` (the table, then the tile sums of level k - 1) and its tile sums.
fn level<'a>(
    table: &'a mut CudaSlice<u32>,
    sums: &'a mut [CudaSlice<u32>],
    k: usize,
) -> (&'a mut CudaSlice<u32>, &'a mut CudaSlice<u32>) {
    if k == 0 {
        (table, &mut sums[0])
    } else {
        let (lower, upper) = sums.split_at_mut(k);
        (&mut lower[k - 1], &mut upper[0])
    }
}
