//! The halo exchange of `CudaSolver` (kernels/halo.cu; CPU twin: the `LocalBackend` impl of
//! `CpuSolver`): routing the held particles into per-partner records, the pinned staging of
//! the outbox and inbox on the copy stream, appending what arrives, the two parts of an
//! overlapped step, and the extent and histogram that dynamic balancing reads.

use super::*;

/// Device and pinned host buffers of the halo exchange (kernels/halo.cu), and the events that
/// time its phases.
pub(super) struct HaloBuffers {
    /// The cuts and the partner slot of every rank, as last uploaded (uploaded again when the
    /// route changes).
    pub(super) route: Option<Route>,
    pub(super) cuts: CudaSlice<f64>,
    pub(super) slot: CudaSlice<u32>,
    /// Records per partner, then kept and kept-owned counts; reused for the extent keys.
    pub(super) counts: CudaSlice<u32>,
    pub(super) offsets: CudaSlice<u32>,
    pub(super) fill: CudaSlice<u32>,
    /// The records, in the words of `Specialisation::records`.
    pub(super) outbox: CudaSlice<u32>,
    pub(super) inbox: CudaSlice<u32>,
    /// Page-locked host copies (not write-combined: the host reads them).
    pub(super) host_out: PinnedHostSlice<u32>,
    pub(super) host_in: PinnedHostSlice<u32>,
    pub(super) histogram: CudaSlice<u32>,
    /// Records in the outbox, and owned particles kept by the last route.
    pub(super) sent: usize,
    pub(super) kept_owned: usize,
    /// The stream of the host copies, beside the kernels of an overlapped step.
    pub(super) copy: Arc<CudaStream>,
    /// 0-1 pack, 1-2 d2h (2 on the copy stream), 3-4 h2d (the main stream waits for the copy
    /// stream's 6), 4-5 unpack.
    pub(super) events: Vec<CudaEvent>,
    /// The events of this exchange were recorded and not read yet.
    pub(super) pending: bool,
}

impl CudaSolver {
    /// The first part of an overlapped step, queued once `staging` knows what arrives: the kept
    /// owned particles kick-drifted and sorted into the first table of B, the densities and
    /// forces of the interior (events 0..=5).
    pub(super) fn begin_overlapped(&mut self, dt: f64, interior: &Interior) -> Result<(), CudaError> {
        self.set_dt(dt);
        self.params.flags = FLAG_KICK_DRIFT | self.density_flag();
        self.params.first_appended = self.input as u32;
        let (a, b) = (self.active, 1 - self.active);
        self.sort_set(SORT_KEPT, Table::Fluid, 0, a, b, [0, 1, 2, 3])?;
        let kept = self.halo.as_ref().map_or(0, |h| h.kept_owned);
        self.params.n_first = kept as u32;
        let f32s = |v: [f64; 3]| v.map(|c| c as f32);
        (self.params.density_lo, self.params.density_hi) = (f32s(interior.density.min), f32s(interior.density.max));
        (self.params.force_lo, self.params.force_hi) = (f32s(interior.force.min), f32s(interior.force.max));
        (self.params.wall_lo, self.params.wall_hi) = (f32s(interior.wall.min), f32s(interior.wall.max));
        self.density_pass(PASS_INTERIOR, kept, b, 4)?;
        self.force_pass(PASS_INTERIOR, kept, b, 5)
    }

    /// The rest of an overlapped step after `unpack`: ghosts and arrivals into the second table
    /// (after the first table's particles in B), the strip's densities and forces, the end of
    /// the step (events 7..=12, then 6).
    pub(super) fn end_overlapped(&mut self) -> Result<Result<StepReport, GuardViolation>, CudaError> {
        let (a, b) = (self.active, 1 - self.active);
        let first = self.params.n_first as usize;
        self.sort_set(SORT_ARRIVED, Table::Second, first, a, b, [7, 8, 9, 10])?;
        self.density_pass(PASS_STRIP, self.sorted, b, 11)?;
        self.keep_densities(b)?;
        self.force_pass(PASS_STRIP, self.sorted, b, 12)?;
        self.active = b;
        let s = self.finish(FLAG_FINAL_KICK)?;
        self.conclude(&s, a, true)
    }

    /// Sizes the buffers of an overlapped step for `incoming` records before its first part
    /// writes B: the particle buffers for the held ones and the arrivals, the second sort's
    /// scratch, the second table for the ghosts and arrivals.
    pub(super) fn size_for(&mut self, incoming: usize) -> Result<(), CudaError> {
        let need = self.input + incoming;
        if need > self.capacity {
            self.grow(need + need / 4)?;
        }
        let CudaSolver { stream, memory, second_cell_of, second_slot_of, .. } = self;
        Self::ensure(stream, memory, second_cell_of, SECOND_CELL_OF, need)?;
        Self::ensure(stream, memory, second_slot_of, SECOND_SLOT_OF, need)?;
        let second = self.sorted - self.halo.as_ref().map_or(0, |h| h.kept_owned) + incoming;
        let mask = self.grid.table_mask(second + second / 4);
        if mask > self.params.second_cell_mask {
            let mut alloc = Allocator { stream: self.stream.clone(), list: std::mem::take(&mut self.memory) };
            alloc.release("second cell table (ghosts and arrivals)");
            let table = alloc.zeros("second cell table (ghosts and arrivals)", mask as usize + 2);
            let longest = mask as usize + 2;
            let scan = if self.scan.lens[0] * SCAN_TILE < longest {
                for _ in 0..self.scan.sums.len() {
                    alloc.release("scan tile sums");
                }
                Some(Scan::new(&mut alloc, longest))
            } else {
                None
            };
            self.memory = alloc.list;
            self.second = table?;
            if let Some(scan) = scan {
                self.scan = scan?;
            }
            self.params.second_cell_mask = mask;
        }
        Ok(())
    }

    /// Page-locked host memory for `len` record words (cacheable, not write-combined: the host
    /// reads what the device writes).
    pub(super) fn pinned(ctx: &Arc<CudaContext>, len: usize) -> Result<PinnedHostSlice<u32>, CudaError> {
        // SAFETY: the memory is only read after a device copy has filled it (staging, unpack).
        unsafe { ctx.alloc_pinned_with_flags::<u32>(len.max(1), 0) }
            .map_err(driver(format!("allocating {len} record words of page-locked host memory")))
    }

    /// The halo buffers, made at the first exchange.
    pub(super) fn halo_buffers(&mut self) -> Result<&mut HaloBuffers, CudaError> {
        if self.halo.is_none() {
            let mut alloc = Allocator { stream: self.stream.clone(), list: std::mem::take(&mut self.memory) };
            let ranks = 1;
            let buffers = HaloBuffers {
                route: None,
                cuts: alloc.zeros("halo: cuts", ranks)?,
                slot: alloc.zeros("halo: partner slots", ranks)?,
                counts: alloc.zeros("halo: counts", MAX_PARTNERS + 2)?,
                offsets: alloc.zeros("halo: offsets", MAX_PARTNERS)?,
                fill: alloc.zeros("halo: fill", MAX_PARTNERS)?,
                outbox: alloc.zeros("halo: outbox", 1)?,
                inbox: alloc.zeros("halo: inbox", 1)?,
                host_out: Self::pinned(&self.ctx, 1)?,
                host_in: Self::pinned(&self.ctx, 1)?,
                histogram: alloc.zeros("halo: histogram", 1)?,
                sent: 0,
                kept_owned: 0,
                copy: self.ctx.new_stream().map_err(driver("creating the copy stream"))?,
                events: (0..7)
                    .map(|_| self.ctx.new_event(Some(sys::CUevent_flags::CU_EVENT_DEFAULT)))
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(driver("creating timing events"))?,
                pending: false,
            };
            self.memory = alloc.list;
            self.halo = Some(buffers);
        }
        Ok(self.halo.as_mut().expect("just made"))
    }

    /// Routes every particle held (CPU twin: `CpuSolver::route`): route_count, the counts to the
    /// host (one small synchronous copy), the partners' offsets back, route_pack.
    pub fn try_route(&mut self, route: &Route) -> Result<Routed, CudaError> {
        let what = "routing the particles for the halo exchange";
        self.halo_buffers()?;
        let words = self.spec.records.words();
        let CudaSolver { stream, memory, halo, state, active, functions, params, ctx, .. } = self;
        let h = halo.as_mut().expect("made above");
        let n = params.n;
        let partners = route.partners.len();
        let (flat, cut_count) = route.flat_cuts();
        if h.route.as_ref() != Some(route) {
            Self::ensure(stream, memory, &mut h.cuts, "halo: cuts", flat.len().max(1))?;
            Self::ensure(stream, memory, &mut h.slot, "halo: partner slots", route.slot.len())?;
            if !flat.is_empty() {
                stream.memcpy_htod(&flat, &mut h.cuts.slice_mut(0..flat.len())).map_err(driver(what))?;
            }
            stream.memcpy_htod(&route.slot, &mut h.slot.slice_mut(0..route.slot.len())).map_err(driver(what))?;
            h.route = Some(route.clone());
        }
        let r = &mut state[*active];
        let route_params = RouteParams {
            n,
            me: route.me as u32,
            ranks: route.layout.ranks.map(|c| c as u32),
            cut_count,
            partners: partners as u32,
            pad: 0,
            halo: route.halo,
        };
        h.events[0].record(stream).map_err(driver("recording a timing event"))?;
        stream.memset_zeros(&mut h.counts).map_err(driver(what))?;
        let cfg = config(grid_for(n as usize));
        let mut l = Launch::new(stream, functions);
        let args = RouteCountArgs {
            cuts: l.read(&h.cuts),
            slot: l.read(&h.slot),
            pos: l.read(&r.pos),
            counts: l.write(&mut h.counts),
        };
        // SAFETY: the cuts (sum of cut_count), a slot per rank, n positions, MAX_PARTNERS + 2
        // counters.
        unsafe { l.launch(cfg, &route_params, args) }?;
        let counts = stream.clone_dtoh(&h.counts.slice(0..partners + 2)).map_err(driver(what))?;
        stream.synchronize().map_err(|source| CudaError::Execution { what, source })?;
        let mut offsets = Vec::with_capacity(partners);
        let mut total = 0usize;
        for &c in &counts[..partners] {
            offsets.push(total as u32);
            total += c as usize;
        }
        Self::ensure(stream, memory, &mut h.outbox, "halo: outbox", total * words)?;
        if partners > 0 {
            stream.memcpy_htod(&offsets, &mut h.offsets.slice_mut(0..partners)).map_err(driver(what))?;
        }
        stream.memset_zeros(&mut h.fill).map_err(driver(what))?;
        let mut l = Launch::new(stream, functions);
        let args = RoutePackArgs {
            cuts: l.read(&h.cuts),
            slot: l.read(&h.slot),
            pos: l.write(&mut r.pos),
            vel: l.read(&r.vel),
            acc: l.read(&r.acc),
            rho: l.read(&r.rho),
            offsets: l.read(&h.offsets),
            fill: l.write(&mut h.fill),
            outbox: l.write(&mut h.outbox).cast(),
        };
        // SAFETY: as route_count, with n velocities and accelerations, n densities (read with
        // SPH_RECORD_DENSITY only), the partners' offsets and fill counters, an outbox of `total`
        // records (words, written as floats' bits).
        unsafe { l.launch(cfg, &route_params, args) }?;
        h.events[1].record(stream).map_err(driver("recording a timing event"))?;
        // The records go to pinned host memory on the copy stream, beside what the main stream
        // queues next (an overlapped step's interior).
        let len = total * words;
        if h.host_out.len() < len {
            h.host_out = Self::pinned(ctx, len + len / 4)?;
        }
        h.copy.wait(&h.events[1]).map_err(driver(what))?;
        if total > 0 {
            let host = &mut h.host_out.as_mut_slice().map_err(driver(what))?[..len];
            h.copy.memcpy_dtoh(&h.outbox.slice(0..len), host).map_err(driver(what))?;
        }
        h.events[2].record(&h.copy).map_err(driver("recording a timing event"))?;
        h.sent = total;
        h.kept_owned = counts[partners + 1] as usize;
        h.pending = true;
        let routed = Routed {
            counts: counts[..partners].iter().map(|&c| c as usize).collect(),
            kept: counts[partners] as usize,
            kept_owned: h.kept_owned,
        };
        self.input = n as usize;
        self.sorted = routed.kept;
        Ok(routed)
    }

    /// The outbox in pinned host memory once its copy is done, and pinned memory for `incoming`
    /// records. An overlapped step's first part is queued here, once the buffers are sized for
    /// what arrives.
    pub fn try_staging(&mut self, incoming: usize) -> Result<Staging<'_>, CudaError> {
        let what = "copying the halo records to the host";
        self.halo_buffers()?;
        let layout = self.spec.records;
        let len = incoming * layout.words();
        let CudaSolver { stream, memory, halo, ctx, .. } = self;
        let h = halo.as_mut().expect("made above");
        // The copy stream writes the device inbox (unpack) ordered by events only, and the
        // solver does not let cudarc track its buffers: a new inbox, allocated and zeroed on the
        // main stream, must be there before the copy stream may write it. Sized here, before an
        // overlapped step queues its interior on the main stream, so that waiting costs nothing.
        if Self::ensure(stream, memory, &mut h.inbox, "halo: inbox", len)? {
            stream.synchronize().map_err(|source| CudaError::Execution { what, source })?;
        }
        if h.host_in.len() < len {
            h.host_in = Self::pinned(ctx, len + len / 4)?;
        }
        if let Some((dt, Some(interior), false)) = self.pending {
            self.size_for(incoming)?;
            self.begin_overlapped(dt, &interior)?;
            self.pending = Some((dt, Some(interior), true));
        }
        let h = self.halo.as_mut().expect("made above");
        h.events[2].synchronize().map_err(|source| CudaError::Execution { what, source })?;
        let outbox = &h.host_out.as_slice().map_err(driver(what))?[..h.sent * layout.words()];
        let inbox = &mut h.host_in.as_mut_slice().map_err(driver(what))?[..len];
        Ok(Staging { layout, outbox, inbox })
    }

    /// Appends the first `len` received records after the held particles (CPU twin:
    /// `CpuSolver::unpack`): copied on the copy stream, appended by a kernel the main stream runs
    /// once they are there, ahead of the rest of the step.
    pub fn try_unpack(&mut self, len: usize) -> Result<(), CudaError> {
        let what = "appending the received halo records";
        let need = self.input + len;
        if need > self.capacity {
            self.grow(need + need / 4)?;
        }
        self.halo_buffers()?;
        let layout = self.spec.records;
        let words = len * layout.words();
        let CudaSolver { stream, halo, state, active, functions, .. } = self;
        let h = halo.as_mut().expect("made above");
        assert!(h.inbox.len() >= words, "unpack of {len} records after staging for fewer");
        h.events[3].record(stream).map_err(driver("recording a timing event"))?;
        let records = &h.host_in.as_slice().map_err(driver(what))?[..words];
        let arrivals = (0..len).filter(|&i| !is_ghost(layout.id(records, i))).count();
        if len > 0 {
            h.copy.memcpy_htod(records, &mut h.inbox.slice_mut(0..words)).map_err(driver(what))?;
        }
        h.events[6].record(&h.copy).map_err(driver("recording a timing event"))?;
        stream.wait(&h.events[6]).map_err(driver(what))?;
        h.events[4].record(stream).map_err(driver("recording a timing event"))?;
        let a = &mut state[*active];
        let mut l = Launch::new(stream, functions);
        let args = UnpackRecordsArgs {
            n: self.input as u32,
            count: len as u32,
            inbox: l.read(&h.inbox).cast(),
            pos: l.write(&mut a.pos),
            vel: l.write(&mut a.vel),
            acc: l.write(&mut a.acc),
            rho: l.write(&mut a.rho),
        };
        // SAFETY: `len` records in the inbox (words, read as floats' bits); the active state has
        // room for input + len (grown above), its densities too with SPH_RECORD_DENSITY (a
        // continuity density).
        unsafe { l.launch(config(grid_for(len)), &(), args) }?;
        h.events[5].record(stream).map_err(driver("recording a timing event"))?;
        self.owned = h.kept_owned + arrivals;
        self.input += len;
        self.sorted += len;
        Ok(())
    }

    /// The halo phases of the last exchange, from its events (after the step that followed it
    /// synchronised the stream).
    pub(super) fn halo_times(&mut self) -> Result<HaloTimes, CudaError> {
        let Some(h) = self.halo.as_mut().filter(|h| h.pending) else {
            return Ok(HaloTimes::default());
        };
        h.pending = false;
        let e = &h.events;
        let seconds = |a: &CudaEvent, b: &CudaEvent| -> Result<f64, CudaError> {
            Ok(a.elapsed_ms(b).map_err(driver("reading a timing event"))? as f64 * 1e-3)
        };
        let d2h = seconds(&e[1], &e[2])?;
        let overlap = match self.pending.take() {
            // The interior ended at the step's event 5; the records were there at the halo's 3.
            Some((_, Some(_), true)) => Some(Overlap { exposed: seconds(&self.events[5], &e[3])?.max(0.0), d2h }),
            _ => None,
        };
        Ok(HaloTimes {
            pack: seconds(&e[0], &e[1])?,
            d2h: if overlap.is_some() { 0.0 } else { d2h },
            h2d: seconds(&e[3], &e[4])?,
            unpack: seconds(&e[4], &e[5])?,
            overlap,
        })
    }

    /// The finite extent along `axis` of the owned particles (CPU twin: `CpuSolver::extent`).
    pub fn try_extent(&mut self, axis: usize) -> Result<(f64, f64), CudaError> {
        let what = "reducing the particles' extent";
        self.halo_buffers()?;
        let CudaSolver { stream, halo, state, active, functions, params, reduce_grid, .. } = self;
        let h = halo.as_mut().expect("made above");
        let start = [ordered_key(f32::NEG_INFINITY); 2];
        stream.memcpy_htod(&start, &mut h.counts.slice_mut(0..2)).map_err(driver(what))?;
        let n = params.n;
        let mut l = Launch::new(stream, functions);
        let args =
            AxisExtentArgs { n, axis: axis as i32, pos: l.read(&state[*active].pos), keys: l.write(&mut h.counts) };
        // SAFETY: n positions, two keys.
        unsafe { l.launch(config(grid_for(n as usize).min(*reduce_grid)), &(), args) }?;
        let keys = stream.clone_dtoh(&h.counts.slice(0..2)).map_err(driver(what))?;
        stream.synchronize().map_err(|source| CudaError::Execution { what, source })?;
        Ok((-(from_ordered_key(keys[1]) as f64), from_ordered_key(keys[0]) as f64))
    }

    /// Owned particles per bin along `axis` (CPU twin: `CpuSolver::histogram`).
    pub fn try_histogram(&mut self, axis: usize, lo: f64, hi: f64, bins: usize) -> Result<Vec<f64>, CudaError> {
        let what = "counting the particles along the balance axis";
        self.halo_buffers()?;
        let CudaSolver { stream, memory, halo, state, active, functions, params, reduce_grid, .. } = self;
        let h = halo.as_mut().expect("made above");
        Self::ensure(stream, memory, &mut h.histogram, "halo: histogram", bins)?;
        stream.memset_zeros(&mut h.histogram).map_err(driver(what))?;
        let n = params.n;
        let mut l = Launch::new(stream, functions);
        let args = AxisHistogramArgs {
            n,
            axis: axis as i32,
            lo,
            scale: bins as f64 / (hi - lo),
            bins: bins as u32,
            pos: l.read(&state[*active].pos),
            counts: l.write(&mut h.histogram),
        };
        // SAFETY: n positions, `bins` counters.
        unsafe { l.launch(config(grid_for(n as usize).min(*reduce_grid)), &(), args) }?;
        let counts = stream.clone_dtoh(&h.histogram.slice(0..bins)).map_err(driver(what))?;
        stream.synchronize().map_err(|source| CudaError::Execution { what, source })?;
        Ok(counts.into_iter().map(|c| c as f64).collect())
    }
}

impl LocalBackend for CudaSolver {
    fn route(&mut self, route: &Route) -> Result<Routed, BackendError> {
        Ok(self.try_route(route)?)
    }

    fn begin_step(&mut self, dt: f64, interior: Option<Interior>) {
        self.pending = Some((dt, interior, false));
    }

    fn end_step(&mut self) -> Result<StepReport, StepError> {
        let result = match self.pending {
            Some((_, Some(_), true)) => self.end_overlapped(),
            Some((dt, _, _)) => self.try_step(dt),
            None => return Err(StepError::Backend(BackendError::Decomposition("end_step without begin_step".into()))),
        };
        match result {
            Ok(Ok(report)) => Ok(report),
            Ok(Err(violation)) => Err(StepError::Guard(violation)),
            Err(e) => Err(StepError::Backend(e.into())),
        }
    }

    fn staging(&mut self, incoming: usize) -> Result<Staging<'_>, BackendError> {
        Ok(self.try_staging(incoming)?)
    }

    fn unpack(&mut self, len: usize) -> Result<(), BackendError> {
        Ok(self.try_unpack(len)?)
    }

    /// Zero when the events cannot be read (the step that follows reports the device failure).
    fn take_halo_times(&mut self) -> HaloTimes {
        self.halo_times().unwrap_or_default()
    }

    fn set_boundary(&mut self, position: Vec<[f32; 3]>, volume: Vec<f32>) -> Result<(), BackendError> {
        Ok(self.try_set_boundary(position, volume)?)
    }

    fn extent(&mut self, axis: usize) -> Result<(f64, f64), BackendError> {
        Ok(self.try_extent(axis)?)
    }

    fn histogram(&mut self, axis: usize, lo: f64, hi: f64, bins: usize) -> Result<Vec<f64>, BackendError> {
        Ok(self.try_histogram(axis, lo, hi, bins)?)
    }

    fn restore_accelerations(&mut self, id: &[u32], acceleration: &[[f32; 3]]) -> Result<(), BackendError> {
        let n = self.params.n as usize;
        let what = "restoring a checkpoint's accelerations";
        let pos4 = self.stream.clone_dtoh(&self.state[self.active].pos.slice(0..n)).map_err(driver(what))?;
        let held = pos4.iter().map(|p| p[3].to_bits());
        let acc = crate::backend::accelerations_for(held, id, acceleration)?;
        let s = &mut self.state[self.active];
        self.stream.memcpy_htod(&acc, &mut s.acc.slice_mut(0..n)).map_err(driver(what))?;
        Ok(self.sync(what)?)
    }
}
