//! The halo protocol between a decomposition (`decomp::Distributed`) and the rank-local backend
//! that holds the particles: which particles go where after a step, in what wire format, and the
//! memory they are staged in. Both backends keep their particles where they compute (host arrays,
//! device buffers); only the routed particles (ghosts and migrants) ever leave it.
//!
//! At the start of every step the backend routes each particle it holds by a `Route`:
//! - a ghost of the last step is dropped (its owner routes it afresh);
//! - an owned particle goes, as an owned particle, to the rank whose subdomain now holds it (its
//!   owner), and as a ghost to every other rank whose subdomain meets the cube of half-width
//!   `halo` around it; this rank keeps it as owned (it is the owner) or as a ghost (within the
//!   halo of this rank), else drops it.
//!
//! So migration and the ghost exchange are one message round per step, and every particle is
//! routed by exactly one rank. The backend packs the records partner by partner (`outbox`), a
//! `decomp::Transport` moves them, and the backend appends what arrives after the particles it
//! kept (`unpack`); the next step's sort puts everything in cell order.

use crate::physics::Model;
use crate::scene::geometry::Region;

/// The partner index of a rank that is not a partner.
pub const NO_SLOT: u32 = u32::MAX;

/// At most this many partners per rank (the destinations of a particle are a 64-bit mask).
pub const MAX_PARTNERS: usize = 64;

/// A particle in a halo or migration message: what the receiving rank needs to kick, drift,
/// sum over and force-evaluate it like its owner does.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Record {
    pub position: [f32; 3],
    pub velocity: [f32; 3],
    pub acceleration: [f32; 3],
    /// The particle id; `GHOST_BIT` set for a ghost copy.
    pub id: u32,
    /// Its density, when the density is state (`physics::density::DensityModel::evolved`);
    /// else not sent.
    pub density: f32,
}

/// The wire format of the records of a run, the same on every transport: 32-bit words per
/// record, the position, velocity and acceleration (3 each), the id, then the fields the scene's
/// effects make state, so that an effect the scene omits adds no bytes: with a continuity
/// density, the density (a ghost's density is its owner's; the receiving rank advances it like
/// the owner does). CUDA twin: `SPH_RECORD_FLOATS` and `SPH_RECORD_DENSITY` in kernels/halo.cu,
/// the id as float bits (`Group::Records` of backend::cuda::config).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecordLayout {
    /// The density travels (a continuity density).
    pub density: bool,
}

impl RecordLayout {
    /// The layout of `model`: each field its effects make particle state travels.
    pub fn of<K, P, V, G>(model: &Model<K, P, V, G>) -> Self {
        RecordLayout { density: model.density.evolved() }
    }

    /// The word of the id.
    const ID: usize = 9;
    /// The word of the density, when it travels.
    const DENSITY: usize = 10;

    /// Words per record.
    pub fn words(self) -> usize {
        Self::DENSITY + self.density as usize
    }

    /// Bytes per record.
    pub fn bytes(self) -> usize {
        self.words() * std::mem::size_of::<u32>()
    }

    /// Appends the words of `r` to `out`.
    pub fn push(self, out: &mut Vec<u32>, r: &Record) {
        let f = |v: [f32; 3]| v.map(f32::to_bits);
        out.extend(f(r.position));
        out.extend(f(r.velocity));
        out.extend(f(r.acceleration));
        out.push(r.id);
        if self.density {
            out.push(r.density.to_bits());
        }
    }

    /// Record `i` of `records` (a density of 0 when it does not travel).
    pub fn read(self, records: &[u32], i: usize) -> Record {
        let w = &records[i * self.words()..(i + 1) * self.words()];
        let v = |at: usize| std::array::from_fn(|c| f32::from_bits(w[at + c]));
        Record {
            position: v(0),
            velocity: v(3),
            acceleration: v(6),
            id: w[Self::ID],
            density: if self.density { f32::from_bits(w[Self::DENSITY]) } else { 0.0 },
        }
    }

    /// The id of record `i` of `records`.
    pub fn id(self, records: &[u32], i: usize) -> u32 {
        records[i * self.words() + Self::ID]
    }
}

/// A backend's host memory for one exchange (`LocalBackend::staging`): the records of the last
/// route, partner after partner, and room for the records to receive, in `layout`.
#[derive(Debug)]
pub struct Staging<'a> {
    pub layout: RecordLayout,
    pub outbox: &'a [u32],
    pub inbox: &'a mut [u32],
}

/// What becomes of a particle at this rank.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Keep {
    /// This rank owns it.
    Owned,
    /// Another rank owns it now, and it lies within this rank's halo: kept as a ghost.
    Ghost,
    /// Neither: removed.
    Drop,
}

/// Where one particle goes (CUDA twin: `route_particle` in kernels/halo.cu).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Destinations {
    pub keep: Keep,
    /// The partner index of its new owner (`NO_SLOT` when this rank keeps owning it).
    pub owner: u32,
    /// Bit k: partner k gets a ghost copy.
    pub ghosts: u64,
}

impl Destinations {
    /// No destination, nothing kept (a ghost of the last step).
    pub const DROPPED: Destinations = Destinations { keep: Keep::Drop, owner: NO_SLOT, ghosts: 0 };

    /// Whether partner `k` gets a record of the particle.
    pub fn sends_to(&self, k: u32) -> bool {
        self.owner == k || self.ghosts >> k & 1 == 1
    }

    /// The id its record for partner `k` carries: `GHOST_BIT` set unless `k` is the new owner.
    pub fn id_for(&self, k: u32, id: u32) -> u32 {
        if self.owner == k {
            id
        } else {
            id | super::GHOST_BIT
        }
    }
}

/// The subdomain index along one axis of coordinate `x`: the cuts at or below it (a point on a
/// cut belongs to the upper side).
pub fn axis_index(cuts: &[f64], x: f64) -> usize {
    cuts.partition_point(|&c| c <= x)
}

/// A coordinate for the layout's comparisons: non-finite counts as -infinity, so that a particle
/// that went bad still has exactly one owner.
pub fn layout_coordinate(c: f32) -> f64 {
    if c.is_finite() {
        c as f64
    } else {
        f64::NEG_INFINITY
    }
}

/// The decomposition's state between steps, as a checkpoint keeps it: the cuts, the compute
/// seconds per rank since the last rebalance, the steps taken, the last drift bound \[m\].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct DecompState {
    pub layout: Layout,
    pub window: Vec<f64>,
    pub steps: u64,
    pub drifted: f64,
}

/// Which rank owns which part of space: cut planes along each axis and the rank grid (a slab
/// has cuts along one axis, a grid along two or three). The outermost subdomains extend to
/// infinity, so every position has exactly one owner. `decomp::layout` places the cuts; this is
/// the geometry a backend routes by.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Layout {
    /// Ranks along each axis; their product is the number of ranks.
    pub ranks: [usize; 3],
    /// Interior cut coordinates along each axis, ascending (`ranks[a] - 1` of them) \[m\].
    pub cuts: [Vec<f64>; 3],
}

impl Layout {
    pub fn size(&self) -> usize {
        self.ranks.iter().product()
    }

    pub(crate) fn rank_of(&self, c: [usize; 3]) -> usize {
        c[0] + self.ranks[0] * (c[1] + self.ranks[1] * c[2])
    }

    pub(crate) fn cell_of(&self, rank: usize) -> [usize; 3] {
        [rank % self.ranks[0], (rank / self.ranks[0]) % self.ranks[1], rank / (self.ranks[0] * self.ranks[1])]
    }

    /// The rank that owns position `x` (a non-finite coordinate counts as -infinity).
    pub fn owner(&self, x: [f32; 3]) -> usize {
        self.rank_of(std::array::from_fn(|a| axis_index(&self.cuts[a], layout_coordinate(x[a]))))
    }

    /// The interval of subdomain index `i` along `axis` (infinite at the ends).
    pub(crate) fn interval(&self, axis: usize, i: usize) -> (f64, f64) {
        let cuts = &self.cuts[axis];
        let lo = if i == 0 { f64::NEG_INFINITY } else { cuts[i - 1] };
        let hi = if i == cuts.len() { f64::INFINITY } else { cuts[i] };
        (lo, hi)
    }

    /// The subdomain of `rank` (infinite at the outer ends).
    pub fn subdomain(&self, rank: usize) -> Region {
        let c = self.cell_of(rank);
        let bounds: [(f64, f64); 3] = std::array::from_fn(|a| self.interval(a, c[a]));
        Region { min: bounds.map(|b| b.0), max: bounds.map(|b| b.1) }
    }
}

/// How a rank routes the particles it holds, for one step: the layout's cuts (the new ones after
/// a rebalance), the halo width and the partner ranks the messages go to.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    pub me: usize,
    pub layout: Layout,
    /// Half-width of the cube around a particle whose ranks get a copy \[m\].
    pub halo: f64,
    /// The partner ranks, in message order.
    pub partners: Vec<usize>,
    /// The partner index of every rank (`NO_SLOT` for the others).
    pub slot: Vec<u32>,
    /// This rank's subdomain per axis (infinite at the ends): a particle whose halo cube lies
    /// inside it on every axis stays here as owned and goes nowhere.
    mine: [(f64, f64); 3],
}

impl Route {
    /// A route over `partners` (at most `MAX_PARTNERS`: checked by the caller).
    pub fn new(me: usize, layout: Layout, halo: f64, partners: Vec<usize>) -> Self {
        debug_assert!(partners.len() <= MAX_PARTNERS);
        let mut slot = vec![NO_SLOT; layout.size()];
        for (k, &p) in partners.iter().enumerate() {
            slot[p] = k as u32;
        }
        let cell = layout.cell_of(me);
        let mine = std::array::from_fn(|a| layout.interval(a, cell[a]));
        Route { me, layout, halo, partners, slot, mine }
    }

    /// The rank that owns position `x`.
    pub fn owner(&self, x: [f32; 3]) -> usize {
        self.layout.owner(x)
    }

    /// Where an owned particle at `x` goes. A new owner that is not a partner (the particle moved
    /// farther than the halo bound, which only a non-finite state allows; the step guard stops
    /// such a run) keeps it here as owned.
    pub fn destinations(&self, x: [f32; 3]) -> Destinations {
        let c = x.map(layout_coordinate);
        // Most particles: both ends of the cube on this rank's side of every cut (the
        // comparisons `axis_index` makes for them in `walk`, so the answer is the walk's).
        if (0..3).all(|a| self.mine[a].0 <= c[a] - self.halo && c[a] + self.halo < self.mine[a].1) {
            return Destinations { keep: Keep::Owned, owner: NO_SLOT, ghosts: 0 };
        }
        self.walk(x)
    }

    /// `destinations` by visiting every subdomain the cube around `x` meets.
    fn walk(&self, x: [f32; 3]) -> Destinations {
        let (l, c) = (&self.layout, x.map(layout_coordinate));
        let owner = l.owner(x);
        let range: [(usize, usize); 3] = std::array::from_fn(|a| {
            (axis_index(&l.cuts[a], c[a] - self.halo), axis_index(&l.cuts[a], c[a] + self.halo))
        });
        let mut d = Destinations { keep: Keep::Drop, owner: NO_SLOT, ghosts: 0 };
        for k in range[2].0..=range[2].1 {
            for j in range[1].0..=range[1].1 {
                for i in range[0].0..=range[0].1 {
                    let r = l.rank_of([i, j, k]);
                    if r == self.me {
                        d.keep = Keep::Ghost;
                    } else if r == owner {
                        d.owner = self.slot[r];
                    } else if self.slot[r] != NO_SLOT {
                        d.ghosts |= 1 << self.slot[r];
                    }
                }
            }
        }
        if d.owner == NO_SLOT {
            d.keep = Keep::Owned;
        }
        d
    }

    /// Whether this rank's subdomain meets the cube of half-width `h` around `x` (a particle it
    /// must hold as a ghost).
    pub fn near_me(&self, x: [f32; 3], h: f64) -> bool {
        let (l, mine) = (&self.layout, self.layout.cell_of(self.me));
        (0..3).all(|a| {
            let c = layout_coordinate(x[a]);
            (axis_index(&l.cuts[a], c - h)..=axis_index(&l.cuts[a], c + h)).contains(&mine[a])
        })
    }

    /// The cut coordinates as one array (x cuts, then y, then z) and the count per axis: what the
    /// CUDA route kernels read.
    pub fn flat_cuts(&self) -> (Vec<f64>, [u32; 3]) {
        let cuts = &self.layout.cuts;
        (cuts.iter().flatten().copied().collect(), cuts.each_ref().map(|c| c.len() as u32))
    }
}

/// What routing left in a backend: the records per partner (in `outbox` order) and the
/// particles it kept.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Routed {
    pub counts: Vec<usize>,
    /// Particles kept (owned and ghosts), before anything arrives.
    pub kept: usize,
    /// Owned particles among them.
    pub kept_owned: usize,
}

/// The halo phases a backend measured in one step \[s\] (the CUDA backend from events on its
/// streams); `mpi` is the transport's.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HaloTimes {
    pub pack: f64,
    pub d2h: f64,
    pub h2d: f64,
    pub unpack: f64,
    /// An overlapped step: what of the message round the device waited for.
    pub overlap: Option<Overlap>,
}

/// How an overlapped step hid its exchange \[s\].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Overlap {
    /// The device's idle time between the end of the interior work and the records' arrival:
    /// the exposed part of the message round.
    pub exposed: f64,
    /// The copy of the records to the host, which ran beside the interior work.
    pub d2h: f64,
}

/// The particles no halo record can reach in a step, which an overlapped step computes while
/// the records travel: those inside `density` (all their neighbours are kept owned particles)
/// and, for the force, inside `force` (their neighbours' densities are complete too).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interior {
    pub density: Region,
    /// The boundary particles whose extrapolated pressure (`physics::wall`) reads only interior
    /// densities.
    pub wall: Region,
    pub force: Region,
}

impl Interior {
    /// For a subdomain whose `cut` sides face other ranks: ghosts come within the drift `d` of
    /// it, arrivals lie within the last step's drift `d_last` inside it, a density reaches the
    /// support `r`, a force `depth` supports (`physics::force_depth`: the neighbours' densities,
    /// 2 r, or through the wall pressures, 3 r), a wall pressure one support less. The margins
    /// grow by a millionth for float32 rounding.
    pub fn of(subdomain: &Region, r: f64, depth: u32, d: f64, d_last: f64) -> Interior {
        let shrink = |m: f64| {
            let m = m * (1.0 + 1e-6);
            Region {
                min: subdomain.min.map(|c| if c.is_finite() { c + m } else { c }),
                max: subdomain.max.map(|c| if c.is_finite() { c - m } else { c }),
            }
        };
        let depth = depth as f64;
        Interior {
            density: shrink(r + d + d_last),
            wall: shrink((depth - 1.0) * r + d + d_last),
            force: shrink(depth * r + d + d_last),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slab3() -> Route {
        // Slabs x < 0, 0 <= x < 1, x >= 1; rank 1 partners with both.
        Route::new(1, Layout { ranks: [3, 1, 1], cuts: [vec![0.0, 1.0], vec![], vec![]] }, 0.1, vec![0, 2])
    }

    #[test]
    fn the_interior_shrinks_only_the_sides_that_face_other_ranks() {
        let slab =
            Region { min: [0.0, f64::NEG_INFINITY, f64::NEG_INFINITY], max: [1.0, f64::INFINITY, f64::INFINITY] };
        let i = Interior::of(&slab, 0.1, 2, 0.01, 0.02);
        assert!((i.density.min[0] - 0.13).abs() < 1e-6 && (i.density.max[0] - 0.87).abs() < 1e-6, "{i:?}");
        assert!((i.force.min[0] - 0.23).abs() < 1e-6 && (i.force.max[0] - 0.77).abs() < 1e-6, "{i:?}");
        assert_eq!(i.force.min[1], f64::NEG_INFINITY, "an open side stays open");
        let walls = Interior::of(&slab, 0.1, 3, 0.01, 0.02);
        assert!((walls.wall.min[0] - 0.23).abs() < 1e-6 && (walls.force.min[0] - 0.33).abs() < 1e-6, "{walls:?}");
    }

    #[test]
    fn a_record_carries_the_density_only_when_it_is_state() {
        let r = Record {
            position: [1.0, -2.0, 3.5],
            velocity: [0.25, f32::MIN_POSITIVE, -0.0],
            acceleration: [9.81, 1e-30, -7.0],
            id: 12 | crate::backend::GHOST_BIT,
            density: 1003.25,
        };
        for (layout, bytes) in [(RecordLayout { density: false }, 40), (RecordLayout { density: true }, 44)] {
            let mut words = Vec::new();
            layout.push(&mut words, &Record { id: 3, ..Record::default() });
            layout.push(&mut words, &r);
            assert_eq!((layout.bytes(), words.len()), (bytes, 2 * layout.words()));
            assert_eq!(layout.id(&words, 1), r.id);
            let back = layout.read(&words, 1);
            let sent = Record { density: if layout.density { r.density } else { 0.0 }, ..r };
            assert_eq!(back, sent, "{layout:?}");
            assert_eq!(back.velocity[2].to_bits(), (-0.0f32).to_bits(), "bit for bit, signs of zeros too");
        }
    }

    #[test]
    fn interior_particles_stay_and_go_nowhere() {
        let d = slab3().destinations([0.5, 7.0, -3.0]);
        assert_eq!(d, Destinations { keep: Keep::Owned, owner: NO_SLOT, ghosts: 0 });
    }

    #[test]
    fn a_particle_near_a_cut_is_a_ghost_for_the_rank_beyond() {
        let d = slab3().destinations([0.95, 0.0, 0.0]);
        assert_eq!(d, Destinations { keep: Keep::Owned, owner: NO_SLOT, ghosts: 0b10 });
        assert!(d.sends_to(1) && !d.sends_to(0));
        assert_eq!(d.id_for(1, 7), 7 | crate::backend::GHOST_BIT);
    }

    #[test]
    fn a_leaver_goes_to_its_owner_and_stays_as_a_ghost_while_near() {
        let r = slab3();
        let near = r.destinations([1.05, 0.0, 0.0]);
        assert_eq!(near, Destinations { keep: Keep::Ghost, owner: 1, ghosts: 0 });
        assert_eq!(near.id_for(1, 7), 7, "owned at its new rank");
        let far = r.destinations([1.5, 0.0, 0.0]);
        assert_eq!(far, Destinations { keep: Keep::Drop, owner: 1, ghosts: 0 });
    }

    #[test]
    fn a_particle_beyond_every_partner_stays_owned() {
        let r = Route::new(0, Layout { ranks: [3, 1, 1], cuts: [vec![0.0, 1.0], vec![], vec![]] }, 0.1, vec![1]);
        assert_eq!(r.destinations([5.0, 0.0, 0.0]).keep, Keep::Owned);
        assert_eq!(r.owner([f32::NAN, 0.0, 0.0]), 0, "non-finite counts as -infinity");
    }

    #[test]
    fn the_interior_short_cut_answers_as_the_walk_does() {
        // A 3 x 2 x 2 grid; every rank; points on a lattice that puts halo-cube faces exactly on
        // cuts (cuts and halo are multiples of 1/8, exact in f32 and f64), non-finite ones too.
        let layout = Layout { ranks: [3, 2, 2], cuts: [vec![0.0, 1.0], vec![0.5], vec![-0.25]] };
        let (mut short, mut total) = (0, 0);
        for me in 0..12 {
            let route = Route::new(me, layout.clone(), 0.125, (0..12).filter(|&r| r != me).collect());
            let coordinate = |i: i32| i as f32 / 16.0;
            for (i, j, k) in (-24..40).flat_map(|i| (-16..24).flat_map(move |j| (-16..12).map(move |k| (i, j, k)))) {
                let x = [coordinate(i), coordinate(j), coordinate(k)];
                let d = route.destinations(x);
                assert_eq!(d, route.walk(x), "rank {me} at {x:?}");
                short += (d == Destinations { keep: Keep::Owned, owner: NO_SLOT, ghosts: 0 }) as usize;
                total += 1;
            }
            for x in [[f32::NAN, 0.0, 0.0], [0.5, f32::INFINITY, 0.0], [0.5, 0.0, f32::NEG_INFINITY]] {
                assert_eq!(route.destinations(x), route.walk(x), "rank {me} at {x:?}");
            }
        }
        // About 1/12 of the points are a given rank's, most of them inside its halo-free core.
        assert!(short > total / 25 && short < total / 12, "{short} of {total} points stay owned and go nowhere");
    }

    #[test]
    fn grid_corners_copy_to_every_rank_around() {
        // 2 x 2 x 1 grid with cuts at 0: a point near the corner of rank 3 (x >= 0, y >= 0).
        let r = Route::new(3, Layout { ranks: [2, 2, 1], cuts: [vec![0.0], vec![0.0], vec![]] }, 0.1, vec![0, 1, 2]);
        let d = r.destinations([0.05, 0.05, 0.0]);
        assert_eq!(d, Destinations { keep: Keep::Owned, owner: NO_SLOT, ghosts: 0b111 });
        assert!(r.near_me([-0.05, -0.05, 0.0], 0.1) && !r.near_me([-0.5, 0.05, 0.0], 0.1));
    }
}
