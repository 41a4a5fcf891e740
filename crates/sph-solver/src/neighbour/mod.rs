//! Block hashing (seed report, section 3.1): space is cut into cubic blocks of the kernel
//! support radius; a particle's key packs its block indices in x, y, z into 64 bits; particles
//! are sorted by key; a block list records each non-empty block's particle range; each block's
//! neighbour list holds the particle ranges of its (up to) 27 neighbour blocks.
//!
//! There is no predefined simulation region: only non-empty blocks exist, found in the sorted
//! keys (a forward merge over consecutive blocks, binary search when it jumps), so memory is
//! proportional to the particle count wherever particles fly.
//! Block indices wrap at 2^21 per axis; two far-apart blocks that share a key merely become
//! extra candidates (every pair is distance-tested), never missed neighbours.
//!
//! Periodic axes use `blocks = floor(period / support)` blocks of size period / blocks
//! (>= support) on that axis; a neighbour range across the period carries the shift to apply to
//! the querying particle (x_i - shift, once per range), so the inner loop never tests
//! periodicity.
//!
//! GPU twin: kernels/hash.cu (`block_key`) and kernels/blocks.cu.

use rayon::prelude::*;

const BITS: u32 = 21;
const MASK: i64 = (1 << BITS) - 1;

#[derive(Debug, Clone, Copy)]
struct PeriodicAxis {
    min: f32,
    period: f32,
    blocks: i64,
    inv_block: f32,
}

/// The block hash function of one scene.
#[derive(Debug, Clone)]
pub struct BlockHash {
    inv_cell: f32,
    periodic: [Option<PeriodicAxis>; 3],
}

/// A contiguous range of particles in neighbour blocks, with the index (into
/// `BlockHash::shifts`) of the shift to subtract from the querying particle's position
/// (non-zero only across a periodic boundary).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NeighbourRange {
    pub start: u32,
    pub end: u32,
    pub shift: u32,
}

/// The neighbour ranges of every block, in compressed rows: block b's ranges are
/// `ranges[offsets[b]..offsets[b + 1]]`, ascending, contiguous ranges with equal shift merged.
#[derive(Debug, Clone, Default)]
pub struct NeighbourTable {
    pub offsets: Vec<u32>,
    pub ranges: Vec<NeighbourRange>,
}

impl NeighbourTable {
    #[inline]
    pub fn of(&self, block: usize) -> &[NeighbourRange] {
        &self.ranges[self.offsets[block] as usize..self.offsets[block + 1] as usize]
    }
}

/// The shift index of "no shift".
pub const NO_SHIFT: u32 = 13;

impl BlockHash {
    /// `support`: the kernel support radius (minimum block size); `periodic[a]`: (min, max) of a
    /// periodic axis, whose period must be at least 3 support radii.
    pub fn new(support: f32, periodic: [Option<(f32, f32)>; 3]) -> Self {
        let periodic = periodic.map(|axis| {
            axis.map(|(min, max)| {
                let period = max - min;
                let blocks = ((period / support).floor() as i64).max(3);
                PeriodicAxis { min, period, blocks, inv_block: blocks as f32 / period }
            })
        });
        Self { inv_cell: 1.0 / support, periodic }
    }

    /// Block coordinates of a position (periodic axes: in [0, blocks)).
    #[inline]
    pub fn coords(&self, p: [f32; 3]) -> [i64; 3] {
        std::array::from_fn(|a| match self.periodic[a] {
            Some(ax) => (((p[a] - ax.min) * ax.inv_block).floor() as i64).clamp(0, ax.blocks - 1),
            None => (p[a] * self.inv_cell).floor() as i64,
        })
    }

    /// The 64-bit key of block coordinates.
    #[inline]
    pub fn key_of(c: [i64; 3]) -> u64 {
        (((c[0] & MASK) << (2 * BITS)) | ((c[1] & MASK) << BITS) | (c[2] & MASK)) as u64
    }

    #[inline]
    pub fn key(&self, p: [f32; 3]) -> u64 {
        Self::key_of(self.coords(p))
    }

    /// Wraps a position on periodic axes into [min, min + period).
    #[inline]
    pub fn wrap(&self, p: &mut [f32; 3]) {
        for (a, axis) in self.periodic.iter().enumerate() {
            if let Some(ax) = axis {
                let t = (p[a] - ax.min) / ax.period;
                p[a] -= t.floor() * ax.period;
                if p[a] >= ax.min + ax.period {
                    p[a] = ax.min;
                }
            }
        }
    }

    /// The neighbour block at offset `d` of block `c`: its key and the index of the shift for
    /// the querying particle (3^2 sx + 3 sy + sz with s in {0: -period, 1: none, 2: +period}).
    #[inline]
    fn neighbour(&self, c: [i64; 3], d: [i64; 3]) -> (u64, u32) {
        let mut n = [0i64; 3];
        let mut shift = 0u32;
        for a in 0..3 {
            n[a] = c[a] + d[a];
            let mut s = 1;
            if let Some(ax) = self.periodic[a] {
                if n[a] < 0 {
                    n[a] += ax.blocks;
                    s = 0;
                } else if n[a] >= ax.blocks {
                    n[a] -= ax.blocks;
                    s = 2;
                }
            }
            shift = 3 * shift + s;
        }
        (Self::key_of(n), shift)
    }

    /// The 27 shift vectors indexed by `NeighbourRange::shift`.
    pub fn shifts(&self) -> [[f32; 3]; 27] {
        let period = self.periodic.map(|ax| ax.map_or(0.0, |ax| ax.period));
        std::array::from_fn(|i| {
            let s = [i / 9, (i / 3) % 3, i % 3];
            std::array::from_fn(|a| (s[a] as f32 - 1.0) * period[a])
        })
    }
}

/// The decoded block coordinates of a key (periodic axes are never wrapped by MASK since their
/// block counts are small and non-negative).
#[inline]
fn decode(key: u64) -> [i64; 3] {
    let k = key as i64;
    [(k >> (2 * BITS)) & MASK, (k >> BITS) & MASK, k & MASK]
}

/// Non-empty blocks of a key-sorted particle array.
#[derive(Debug, Clone, Default)]
pub struct BlockList {
    /// Sorted unique keys.
    pub keys: Vec<u64>,
    /// `starts[b]..starts[b + 1]` is block b's particle range; len = keys.len() + 1.
    pub starts: Vec<u32>,
    /// The block of every particle.
    pub block_of: Vec<u32>,
}

impl BlockList {
    /// Builds the list from keys sorted ascending.
    pub fn build(sorted_keys: &[u64]) -> Self {
        let mut list = Self::default();
        list.rebuild(sorted_keys);
        list
    }

    /// Rebuilds in place (reusing memory) from keys sorted ascending.
    pub fn rebuild(&mut self, sorted_keys: &[u64]) {
        self.keys.clear();
        self.starts.clear();
        self.block_of.clear();
        for (i, &k) in sorted_keys.iter().enumerate() {
            if self.keys.last() != Some(&k) {
                self.keys.push(k);
                self.starts.push(i as u32);
            }
            self.block_of.push(self.keys.len() as u32 - 1);
        }
        self.starts.push(sorted_keys.len() as u32);
    }

    pub fn len(&self) -> usize {
        self.keys.len()
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }
}

/// Block chunk size for building the neighbour table in parallel.
const CHUNK: usize = 1024;

/// Finds the blocks of `targets` for keys that mostly increase from one query to the next (the
/// neighbours of consecutive blocks): a forward scan from the last position, falling back to a
/// binary search when the key went backwards or is far ahead.
#[derive(Debug, Clone, Copy)]
struct Cursor {
    at: usize,
}

impl Cursor {
    #[inline]
    fn find(&mut self, keys: &[u64], key: u64) -> Option<usize> {
        if self.at > 0 && keys.get(self.at - 1).is_some_and(|&k| k >= key) || self.at > keys.len() {
            self.at = keys.partition_point(|&k| k < key);
        } else {
            let mut steps = 0;
            while self.at < keys.len() && keys[self.at] < key {
                self.at += 1;
                steps += 1;
                if steps == 8 {
                    self.at += keys[self.at..].partition_point(|&k| k < key);
                    break;
                }
            }
        }
        (keys.get(self.at) == Some(&key)).then_some(self.at)
    }
}

/// The merged neighbour ranges (into `targets`) of the block with key `key`; returns the count.
fn block_ranges(
    hash: &BlockHash,
    key: u64,
    targets: &BlockList,
    cursors: &mut [Cursor; 27],
    out: &mut [NeighbourRange; 27],
) -> usize {
    let c = decode(key);
    let mut found = [NeighbourRange { start: 0, end: 0, shift: NO_SHIFT }; 27];
    let mut len = 0;
    let mut slot = 0;
    for dx in -1..=1 {
        for dy in -1..=1 {
            for dz in -1..=1 {
                let (k, shift) = hash.neighbour(c, [dx, dy, dz]);
                if let Some(b) = cursors[slot].find(&targets.keys, k) {
                    found[len] = NeighbourRange { start: targets.starts[b], end: targets.starts[b + 1], shift };
                    len += 1;
                }
                slot += 1;
            }
        }
    }
    let found = &mut found[..len];
    // Ascending already unless a key wrapped (negative block indices, periodic axes).
    if !found.is_sorted_by_key(|r| r.start) {
        found.sort_unstable_by_key(|r| r.start);
    }
    let mut merged = 0usize;
    for &r in found.iter() {
        if merged > 0 && out[merged - 1].end == r.start && out[merged - 1].shift == r.shift {
            out[merged - 1].end = r.end;
        } else {
            out[merged] = r;
            merged += 1;
        }
    }
    merged
}

/// For every block of `blocks`, the particle ranges of `targets` (possibly the same list) in its
/// 27 neighbour blocks.
pub fn neighbour_table(hash: &BlockHash, blocks: &BlockList, targets: &BlockList, table: &mut NeighbourTable) {
    let parts: Vec<(Vec<u32>, Vec<NeighbourRange>)> = blocks
        .keys
        .par_chunks(CHUNK)
        .map(|keys| {
            let mut counts = Vec::with_capacity(keys.len());
            let mut ranges = Vec::with_capacity(keys.len() * 9);
            let mut buf = [NeighbourRange { start: 0, end: 0, shift: NO_SHIFT }; 27];
            let mut cursors = [Cursor { at: usize::MAX }; 27];
            for &key in keys {
                let n = block_ranges(hash, key, targets, &mut cursors, &mut buf);
                counts.push(n as u32);
                ranges.extend_from_slice(&buf[..n]);
            }
            (counts, ranges)
        })
        .collect();
    table.offsets.clear();
    table.ranges.clear();
    table.offsets.push(0);
    let mut total = 0u32;
    for (counts, ranges) in &parts {
        for &c in counts {
            total += c;
            table.offsets.push(total);
        }
        table.ranges.extend_from_slice(ranges);
    }
}

/// The merged neighbour ranges of `targets` around an arbitrary point (for probes).
pub fn point_ranges(hash: &BlockHash, p: [f32; 3], targets: &BlockList) -> Vec<NeighbourRange> {
    let mut buf = [NeighbourRange { start: 0, end: 0, shift: NO_SHIFT }; 27];
    let mut cursors = [Cursor { at: usize::MAX }; 27];
    let n = block_ranges(hash, BlockHash::key_of(hash.coords(p)), targets, &mut cursors, &mut buf);
    buf[..n].to_vec()
}

/// Sorts particle indices by key: fills `order` with (key, index) sorted ascending.
pub fn sort_by_key(hash: &BlockHash, pos: &[[f32; 3]], order: &mut Vec<(u64, u32)>) {
    order.resize(pos.len(), (0, 0));
    order.par_iter_mut().zip(pos.par_iter()).enumerate().for_each(|(i, (o, p))| *o = (hash.key(*p), i as u32));
    order.par_sort_unstable();
}
