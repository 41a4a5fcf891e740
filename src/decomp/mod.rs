//! Domain decomposition over ranks: slabs, 2D/3D grids and dynamic (cost-balanced) slabs,
//! with ghost (halo) exchange and migration over non-blocking point-to-point messages.
//!
//! `Distributed` is a `Backend` over a rank-local backend (CPU or CUDA) and a `Communicator`.
//! Each rank owns the particles in its subdomain (`Layout`). Before a step it receives, from
//! every rank within reach, copies (ghosts, `backend::GHOST_BIT`) of their particles within
//!
//!   h = 2 r + 2 d,   d = (max |v| + max |a| dt / 2) dt   (the farthest a particle drifts),
//!
//! of its subdomain, with their accelerations. The local backend then runs the ordinary step on
//! owned + ghost particles: ghosts are kicked and drifted exactly as their owners kick and drift
//! them, so after the drift every neighbour (within r) of an owned particle is present, and so
//! is every neighbour of those neighbours (within 2 r), whose densities the force pass reads.
//! The owned particles' densities, forces and velocities are therefore those of a single-rank
//! run, up to the order of the sums (float32 rounding). This "double halo" costs about twice the
//! ghosts of a halo of width r but needs one message round per step instead of two (positions
//! before the density pass, densities before the force pass); see docs/decomposition.md.
//!
//! After the step the owned particles that left the subdomain go to their new owners. Every
//! exchange is with the partner ranks (`Layout::partners`: subdomains within h), a symmetric
//! relation, so each rank posts its receives and sends at once with no ordering (no even/odd
//! phases, no deadlock for any rank count, empty ranks included). The dynamic decomposition moves
//! its cuts every `interval` steps, when the measured compute time per rank is imbalanced by
//! more than `tolerance` (hysteresis), so that each rank gets an equal share of the measured cost
//! (a histogram of particles along the axis weighted by their rank's cost per particle).

pub mod layout;

use bytemuck::{Pod, Zeroable};

pub use layout::Layout;

use crate::backend::{
    self, is_ghost, timed, Backend, BackendChoice, BackendError, GuardViolation, Particles, PhaseTimes, Quantity,
    RankStep, Snapshot, StepError, StepReport, GHOST_BIT,
};
use crate::comm::Communicator;
use crate::scene::{Decomposition, Probe, Scene};

/// Bins of the cost histogram along the dynamic axis.
const BALANCE_BINS: usize = 4096;

/// A decomposed run could not start.
#[derive(Debug, thiserror::Error)]
pub enum DecompError {
    #[error("{0}")]
    Layout(String),
    #[error(transparent)]
    Backend(#[from] BackendError),
}

/// A particle in a ghost or migration message.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct Record {
    position: [f32; 3],
    velocity: [f32; 3],
    acceleration: [f32; 3],
    id: u32,
}

impl Record {
    fn of(p: &Particles, i: usize) -> Self {
        Record { position: p.position[i], velocity: p.velocity[i], acceleration: p.acceleration[i], id: p.id[i] }
    }

    fn push_into(&self, p: &mut Particles, id_bits: u32) {
        p.position.push(self.position);
        p.velocity.push(self.velocity);
        p.acceleration.push(self.acceleration);
        p.id.push(self.id | id_bits);
    }
}

/// A particle of a frame gathered on rank 0.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct FrameRecord {
    position: [f32; 3],
    velocity: [f32; 3],
    acceleration: [f32; 3],
    density: f32,
    pressure: f32,
    id: u32,
    neighbours: u32,
}

/// What every rank tells every other rank after each step (one all-gather).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
struct StepRow {
    hash: f64,
    sort: f64,
    blocks: f64,
    density: f64,
    force: f64,
    integrate: f64,
    exchange: f64,
    migrate: f64,
    owned: f64,
    ghosts: f64,
    migrated: f64,
    bytes_sent: f64,
    max_speed: f64,
    max_accel: f64,
    max_density_error: f64,
    neighbour_sum: f64,
    /// 1 when the rank's guard found a violation.
    violation: f64,
    /// 1 when the rank's backend failed.
    failed: f64,
    particle: f64,
    quantity: f64,
    value: f64,
    limit: f64,
    checked: f64,
}

impl StepRow {
    fn times(&self) -> PhaseTimes {
        PhaseTimes {
            hash: self.hash,
            sort: self.sort,
            blocks: self.blocks,
            density: self.density,
            force: self.force,
            integrate: self.integrate,
            exchange: self.exchange,
            migrate: self.migrate,
        }
    }

    fn with_times(mut self, t: &PhaseTimes) -> Self {
        self.hash = t.hash;
        self.sort = t.sort;
        self.blocks = t.blocks;
        self.density = t.density;
        self.force = t.force;
        self.integrate = t.integrate;
        self.exchange = t.exchange;
        self.migrate = t.migrate;
        self
    }

    fn with_report(mut self, r: &StepReport, owned: usize) -> Self {
        self.owned = owned as f64;
        self.max_speed = r.max_speed;
        self.max_accel = r.max_accel;
        self.max_density_error = r.max_density_error;
        self.neighbour_sum = r.mean_neighbours * owned as f64;
        self
    }

    fn violation(&self) -> GuardViolation {
        GuardViolation {
            particle: self.particle as u32,
            quantity: Quantity::ALL[self.quantity as usize],
            value: self.value,
            limit: self.limit,
        }
    }
}

/// Outgoing messages to the partner ranks.
struct Outbox {
    slot: Vec<usize>,
    messages: Vec<Vec<Record>>,
}

impl Outbox {
    fn new(size: usize, partners: &[usize]) -> Self {
        let mut slot = vec![usize::MAX; size];
        for (k, &p) in partners.iter().enumerate() {
            slot[p] = k;
        }
        Self { slot, messages: vec![Vec::new(); partners.len()] }
    }

    /// Queues a record for `rank`; false when `rank` is not a partner.
    fn push(&mut self, rank: usize, record: Record) -> bool {
        match self.slot[rank] {
            usize::MAX => false,
            k => {
                self.messages[k].push(record);
                true
            }
        }
    }

    fn records(&self) -> u64 {
        self.messages.iter().map(|m| m.len() as u64).sum()
    }

    /// Sends everything; returns the records received and the bytes sent.
    fn send(self, comm: &dyn Communicator, partners: &[usize]) -> (Vec<Record>, u64) {
        let bytes: Vec<Vec<u8>> = self.messages.iter().map(|m| bytemuck::cast_slice(m).to_vec()).collect();
        let sent = bytes.iter().map(|b| b.len() as u64).sum();
        let incoming = comm.exchange(partners, &bytes);
        (incoming.iter().flat_map(|b| bytemuck::pod_collect_to_vec::<u8, Record>(b)).collect(), sent)
    }
}

/// A backend over ranks.
pub struct Distributed<'c> {
    comm: &'c dyn Communicator,
    decomposition: Decomposition,
    layout: Layout,
    support: f64,
    local: Box<dyn Backend>,
    /// The owned particles the next step starts from.
    owned: Particles,
    /// The owned particles of the last good state, every field (for frames).
    frame: Snapshot,
    report: StepReport,
    ranks: Vec<RankStep>,
    total: usize,
    /// Compute seconds per rank since the last rebalance.
    window: Vec<f64>,
    steps: u64,
    check_ownership: bool,
}

impl<'c> Distributed<'c> {
    /// Splits the scene's initial particles over the ranks of `comm` and builds each rank's
    /// backend (a CUDA backend on the GPU of the rank's node-local index). The string says what
    /// `auto` chose and where each rank runs (rank 0 prints it).
    pub fn new(
        comm: &'c dyn Communicator,
        scene: &Scene,
        choice: BackendChoice,
    ) -> Result<(Self, String), DecompError> {
        let all = Particles::of_scene(scene);
        let layout = Layout::new(scene, comm.size(), &all.position).map_err(DecompError::Layout)?;
        let me = comm.rank();
        let support = scene.fluid.kernel_radius;
        let mut owned = Particles::default();
        let mut ghosts = Particles::default();
        let mut near = Vec::new();
        for i in 0..all.len() {
            let owner = layout.owner(all.position[i]);
            if owner == me {
                owned.push_from(&all, i);
            } else {
                layout.near(all.position[i], 2.0 * support, owner, &mut near);
                if near.contains(&me) {
                    Record::of(&all, i).push_into(&mut ghosts, GHOST_BIT);
                }
            }
        }
        let total = all.len();
        drop(all);
        let placement = comm.placement();
        let mut local_set = owned;
        for i in 0..ghosts.len() {
            local_set.push_from(&ghosts, i);
        }
        let (local, note) = backend::create_from(scene, choice, local_set, placement.node_rank)?;
        let line = format!(
            "rank {me} on {} (node rank {} of {}): {} {}",
            placement.host,
            placement.node_rank,
            placement.node_size,
            local.name(),
            local.device()
        );
        let lines: Vec<String> = comm
            .all_gather_bytes(line.as_bytes())
            .into_iter()
            .map(|b| String::from_utf8_lossy(&b).into_owned())
            .collect();
        let r = layout.ranks;
        let mut device = format!("ranks {} x {} x {}; {}", r[0], r[1], r[2], lines.join("; "));
        let key = format!("{} {}", placement.host, local.device());
        let keys = comm.all_gather_bytes(key.as_bytes());
        let distinct: std::collections::BTreeSet<&Vec<u8>> = keys.iter().collect();
        if local.name() == "cuda" && distinct.len() < keys.len() {
            device.push_str(&format!("; {} ranks share {} GPUs", keys.len(), distinct.len()));
        }
        let placement = match note {
            Some(n) => format!("{n}; {device}"),
            None => device,
        };
        let mut d = Distributed {
            comm,
            decomposition: scene.decomposition.clone(),
            layout,
            support,
            local,
            owned: Particles::default(),
            frame: Snapshot::default(),
            report: StepReport::default(),
            ranks: Vec::new(),
            total,
            window: vec![0.0; comm.size()],
            steps: 0,
            check_ownership: std::env::var_os("SPH_CHECK_OWNERSHIP").is_some_and(|v| v != "0"),
        };
        d.frame = d.local.snapshot().without_ghosts();
        d.owned = Particles::of_snapshot(&d.frame);
        let report = d.local.report();
        let row = StepRow::default().with_report(&report, d.owned.len());
        d.absorb(&d.gather(row));
        Ok((d, placement))
    }

    fn gather(&self, row: StepRow) -> Vec<StepRow> {
        let all = self.comm.all_gather(bytemuck::cast_slice(std::slice::from_ref(&row)));
        bytemuck::pod_collect_to_vec(&all)
    }

    /// The global report and per-rank figures of one step's rows.
    fn absorb(&mut self, rows: &[StepRow]) {
        let owned: f64 = rows.iter().map(|r| r.owned).sum();
        let slowest = rows.iter().max_by(|a, b| a.times().total().total_cmp(&b.times().total())).copied();
        self.report = StepReport {
            times: slowest.unwrap_or_default().times(),
            max_speed: rows.iter().map(|r| r.max_speed).fold(0.0, f64::max),
            max_accel: rows.iter().map(|r| r.max_accel).fold(0.0, f64::max),
            max_density_error: rows.iter().map(|r| r.max_density_error).fold(0.0, f64::max),
            mean_neighbours: rows.iter().map(|r| r.neighbour_sum).sum::<f64>() / owned.max(1.0),
        };
        self.total = owned as usize;
        self.ranks = rows
            .iter()
            .enumerate()
            .map(|(rank, r)| RankStep {
                rank: rank as u32,
                owned: r.owned as u64,
                ghosts: r.ghosts as u64,
                migrated: r.migrated as u64,
                bytes_sent: r.bytes_sent as u64,
                times: r.times(),
                ownership_checked: r.checked > 0.0,
            })
            .collect();
        for (w, r) in self.window.iter_mut().zip(rows) {
            *w += r.times().compute();
        }
    }

    /// Hands the particles outside this rank's subdomain to their owners among `partners`.
    /// Returns the rank's particles after the exchange, and the records and bytes sent. A
    /// particle whose owner is out of reach (it moved farther than the halo bound, which only a
    /// non-finite state allows; the guard stops such a run) stays where it is.
    fn migrate(&self, partners: &[usize], particles: &Particles) -> (Particles, u64, u64) {
        let me = self.comm.rank();
        let mut out = Outbox::new(self.comm.size(), partners);
        let mut kept = Particles::default();
        for i in 0..particles.len() {
            let owner = self.layout.owner(particles.position[i]);
            if owner == me || !out.push(owner, Record::of(particles, i)) {
                kept.push_from(particles, i);
            }
        }
        let migrated = out.records();
        let (incoming, bytes) = out.send(self.comm, partners);
        for r in &incoming {
            r.push_into(&mut kept, 0);
        }
        (kept, migrated, bytes)
    }

    /// The owned particles plus ghost copies of the partners' particles within `h` of this
    /// rank's subdomain; the ghost count and bytes sent.
    fn with_ghosts(&self, partners: &[usize], h: f64) -> (Particles, u64, u64) {
        let me = self.comm.rank();
        let mut out = Outbox::new(self.comm.size(), partners);
        let mut near = Vec::new();
        for i in 0..self.owned.len() {
            self.layout.near(self.owned.position[i], h, me, &mut near);
            for &r in &near {
                let queued = out.push(r, Record::of(&self.owned, i));
                debug_assert!(queued, "rank {r} is within {h} m but not a partner");
            }
        }
        let (incoming, bytes) = out.send(self.comm, partners);
        let mut set = self.owned.clone();
        for r in &incoming {
            r.push_into(&mut set, GHOST_BIT);
        }
        (set, incoming.len() as u64, bytes)
    }

    /// Every particle id on exactly one rank (gathered on every rank; `SPH_CHECK_OWNERSHIP=1`).
    fn assert_ownership(&self, owned: &Particles) {
        let lists = self.comm.all_gather_bytes(bytemuck::cast_slice(&owned.id));
        let mut seen = vec![u32::MAX; self.total];
        for (rank, bytes) in lists.iter().enumerate() {
            for id in bytemuck::pod_collect_to_vec::<u8, u32>(bytes) {
                let slot = seen.get_mut(id as usize).unwrap_or_else(|| panic!("rank {rank} holds unknown id {id}"));
                assert!(*slot == u32::MAX, "particle {id} is on ranks {} and {rank}", *slot);
                *slot = rank as u32;
            }
        }
        if let Some(id) = seen.iter().position(|&r| r == u32::MAX) {
            panic!("particle {id} is on no rank after step {}", self.steps + 1);
        }
    }

    /// Moves the cuts of a dynamic decomposition when the compute time of the last window is
    /// imbalanced by more than `tolerance`; particles go to their new owners (any rank).
    fn rebalance(&mut self, axis: usize, tolerance: f64) {
        let size = self.comm.size();
        let mean = self.window.iter().sum::<f64>() / size as f64;
        let max = self.window.iter().copied().fold(0.0, f64::max);
        let cost = self.window[self.comm.rank()];
        self.window.iter_mut().for_each(|w| *w = 0.0);
        if mean <= 0.0 || max / mean - 1.0 <= tolerance {
            return;
        }
        let coords = || self.owned.position.iter().map(|p| p[axis] as f64).filter(|c| c.is_finite());
        let lo_hi = [-coords().fold(f64::INFINITY, f64::min), coords().fold(f64::NEG_INFINITY, f64::max)];
        let extent = self.comm.all_gather(&lo_hi);
        let lo = -extent.iter().step_by(2).copied().fold(f64::NEG_INFINITY, f64::max);
        let hi = extent.iter().skip(1).step_by(2).copied().fold(f64::NEG_INFINITY, f64::max);
        let mut histogram = vec![0.0; BALANCE_BINS];
        if hi > lo {
            let per_particle = cost / self.owned.len().max(1) as f64;
            let scale = BALANCE_BINS as f64 / (hi - lo);
            for c in coords() {
                histogram[(((c - lo) * scale) as usize).min(BALANCE_BINS - 1)] += per_particle;
            }
        }
        self.comm.sum(&mut histogram);
        self.layout = self.layout.rebalanced(axis, lo, hi, &histogram);
        let everyone: Vec<usize> = (0..size).filter(|&r| r != self.comm.rank()).collect();
        let owned = std::mem::take(&mut self.owned);
        self.owned = self.migrate(&everyone, &owned).0;
    }

    /// The current cuts.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Checks after every migration that each particle id is on exactly one rank (a collective:
    /// every rank must set the same; `SPH_CHECK_OWNERSHIP=1` sets it for `sph run`).
    pub fn set_ownership_checks(&mut self, on: bool) {
        self.check_ownership = on;
    }
}

impl Backend for Distributed<'_> {
    fn name(&self) -> &'static str {
        self.local.name()
    }

    /// Rank 0's device (`Distributed::new` says where every rank runs).
    fn device(&self) -> String {
        self.local.device()
    }

    fn fluid_particles(&self) -> usize {
        self.total
    }

    fn boundary_particles(&self) -> usize {
        self.local.boundary_particles()
    }

    fn report(&self) -> StepReport {
        self.report
    }

    fn step(&mut self, dt: f64) -> Result<StepReport, StepError> {
        let mut times = PhaseTimes::default();
        if let Decomposition::Dynamic { axis, interval, tolerance } = self.decomposition {
            if self.steps > 0 && self.steps.is_multiple_of(interval.max(1) as u64) {
                timed(&mut times.migrate, || self.rebalance(axis, tolerance));
            }
        }
        let me = self.comm.rank();
        let drift = (self.report.max_speed + 0.5 * self.report.max_accel * dt) * dt;
        // 0.1 % and a micro-support over the drift bound absorb float32 rounding.
        let h = 2.0 * self.support * (1.0 + 1e-6) + 2.0 * drift * 1.001;
        let partners = self.layout.partners(me, h);
        let (ghosts, halo_bytes, loaded) = timed(&mut times.exchange, || {
            let (set, ghosts, bytes) = self.with_ghosts(&partners, h);
            (ghosts, bytes, self.local.load(&set))
        });
        let result = loaded.map_err(StepError::Backend).and_then(|()| self.local.step(dt));
        let failed = matches!(result, Err(StepError::Backend(_)));
        let local = match &result {
            Ok(r) => *r,
            Err(_) => self.local.report(),
        };
        let t = local.times;
        times = PhaseTimes { exchange: times.exchange, migrate: times.migrate, ..t };
        // A failed device has no state to copy: the rank still takes part in the exchange.
        let (frame, owned, migrated, migrate_bytes) = timed(&mut times.migrate, || {
            let frame = if failed { self.frame.clone() } else { self.local.snapshot().without_ghosts() };
            let (owned, migrated, bytes) = self.migrate(&partners, &Particles::of_snapshot(&frame));
            (frame, owned, migrated, bytes)
        });
        if self.check_ownership {
            self.assert_ownership(&owned);
        }
        let mut row = StepRow::default().with_times(&times).with_report(&local, owned.len());
        row.ghosts = ghosts as f64;
        row.migrated = migrated as f64;
        row.bytes_sent = (halo_bytes + migrate_bytes) as f64;
        row.checked = if self.check_ownership { 1.0 } else { 0.0 };
        row.failed = if failed { 1.0 } else { 0.0 };
        if let Err(StepError::Guard(v)) = &result {
            row.violation = 1.0;
            row.particle = v.particle as f64;
            row.quantity = Quantity::ALL.iter().position(|q| *q == v.quantity).unwrap_or(0) as f64;
            row.value = v.value;
            row.limit = v.limit;
        }
        let rows = self.gather(row);
        if failed {
            return result;
        }
        if let Some(rank) = rows.iter().position(|r| r.failed > 0.0) {
            return Err(StepError::Backend(BackendError::RankFailed(rank)));
        }
        if let Some(bad) = rows.iter().find(|r| r.violation > 0.0) {
            return Err(StepError::Guard(bad.violation()));
        }
        self.owned = owned;
        self.frame = frame;
        self.absorb(&rows);
        self.steps += 1;
        Ok(self.report)
    }

    fn probe(&mut self, probes: &[Probe]) -> Vec<f64> {
        let local = self.local.probe(probes);
        let all = self.comm.all_gather(&local);
        let per_rank = |k: usize| all.iter().skip(k).step_by(probes.len().max(1)).copied();
        probes
            .iter()
            .enumerate()
            .map(|(k, p)| match p {
                Probe::KineticEnergy { .. } => per_rank(k).sum(),
                Probe::PressureAt { at, .. } => all[self.layout.owner(at.map(|c| c as f32)) * probes.len() + k],
                Probe::SurgeFront { .. } | Probe::WaterHeight { .. } | Probe::DensityError { .. } => {
                    per_rank(k).fold(f64::NEG_INFINITY, f64::max)
                }
            })
            .collect()
    }

    /// The whole fluid on rank 0 (gathered); empty on the other ranks.
    fn snapshot(&mut self) -> Snapshot {
        let f = &self.frame;
        let records: Vec<FrameRecord> = (0..f.id.len())
            .map(|i| FrameRecord {
                position: f.position[i],
                velocity: f.velocity[i],
                acceleration: f.acceleration[i],
                density: f.density[i],
                pressure: f.pressure[i],
                id: f.id[i],
                neighbours: f.neighbours[i],
            })
            .collect();
        let Some(parts) = self.comm.gather_bytes(bytemuck::cast_slice(&records)) else {
            return Snapshot::default();
        };
        let mut s = Snapshot::default();
        for r in parts.iter().flat_map(|b| bytemuck::pod_collect_to_vec::<u8, FrameRecord>(b)) {
            s.position.push(r.position);
            s.velocity.push(r.velocity);
            s.acceleration.push(r.acceleration);
            s.density.push(r.density);
            s.pressure.push(r.pressure);
            s.id.push(r.id);
            s.neighbours.push(r.neighbours);
        }
        s
    }

    /// Takes the particles of the whole fluid (every rank passes the same set) and keeps those
    /// this rank owns.
    fn load(&mut self, particles: &Particles) -> Result<(), BackendError> {
        let me = self.comm.rank();
        let mut owned = Particles::default();
        for i in (0..particles.len()).filter(|&i| !is_ghost(particles.id[i])) {
            if self.layout.owner(particles.position[i]) == me {
                owned.push_from(particles, i);
            }
        }
        self.owned = owned;
        Ok(())
    }

    fn ranks(&self) -> Vec<RankStep> {
        self.ranks.clone()
    }

    /// Rank 0's device memory per particle it holds (owned and ghosts).
    fn bytes_per_particle(&self) -> Option<f64> {
        self.local.bytes_per_particle()
    }
}
