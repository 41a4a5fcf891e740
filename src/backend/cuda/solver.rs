//! `CudaSolver`: the whole step on the device, with the semantics of `backend::cpu::CpuSolver`.
//!
//! State A (the last good state, cell-sorted) and state B are double buffers of positions
//! (float4: x, y, z and the particle id in the w lane), velocities and accelerations; density and
//! neighbour counts are single buffers. One step (CPU twin: `CpuSolver::step`):
//! 1. hash (kernels/hash.cu `count_fluid`): kick-drift A (not stored), block -> cell, atomic slot
//!    per cell; the cell and slot go to the density and neighbour buffers, free at that point;
//! 2. blocks (kernels/scan.cu): exclusive scan of the cell counters = cell starts;
//! 3. sort (`scatter_fluid`): kick-drift again, write each particle to B at start + slot;
//! 4. density, 5. force (kernels/density.cu, force.cu) on B;
//! 6. integrate (kernels/integrate.cu `finish_step`): second half kick, guard, reductions; the
//!    host copies back one `Scalars` struct (56 bytes): the only transfer of a step.
//!
//! A is untouched by the step, so the guard's rollback keeps A and re-sorts it into B without a
//! kick (copying accelerations), then recomputes densities and neighbour counts from the same
//! positions (they may differ from the stored ones in the last bits, since the order of the sums
//! within a cell is that of the atomics).
//!
//! Boundary particles (Akinci et al. 2012) are sorted into their own cell table once, with their
//! pseudo-masses Psi_b = rho0 V_b (CPU twin: `CpuSolver::init_boundary`) in the w lane.

use std::sync::Arc;

use cudarc::driver::{
    sys, CudaContext, CudaEvent, CudaFunction, CudaSlice, CudaStream, DeviceRepr, DriverError, LaunchConfig,
    PinnedHostSlice, PushKernelArg, ValidAsZeroBits,
};

use super::config::{Specialisation, BLOCK};
use super::grid::{CellGrid, PeriodicAxis};
use super::kernels::{Kernel, KernelFile};
use super::params::{
    from_ordered_key, ordered_key, quantity, RouteParams, Scalars, StepParams, FLAG_COPY_ACCEL, FLAG_DENSITY_STATE,
    FLAG_FINAL_KICK, FLAG_KICK_DRIFT, NO_VIOLATION, PASS_ALL, PASS_INTERIOR, PASS_STRIP, SORT_ALL, SORT_ARRIVED,
    SORT_KEPT,
};
use super::{nvrtc, CudaError};
use crate::backend::halo::{HaloTimes, Interior, Overlap, Route, Routed, Staging, MAX_PARTNERS};
use crate::backend::{
    is_ghost, probe_frame, Backend, BackendError, GaugeLine, GuardViolation, LocalBackend, Particles, PhaseTimes,
    ProbeFrame, Sampled, Snapshot, StepError, StepReport,
};
use crate::neighbour::BlockHash;
use crate::scene::geometry::{self, Region, WallBox};
use crate::scene::{Probe, Scene};

/// Elements per scan tile (CUDA twin: `SPH_SCAN_TILE` in kernels/scan.cu).
const SCAN_TILE: usize = BLOCK as usize * 8;

/// Device memory of one buffer.
#[derive(Debug, Clone)]
pub struct Allocation {
    pub name: &'static str,
    pub bytes: usize,
}

/// What the driver reports of one loaded kernel, at the solver's block size: the resources it
/// takes and the occupancy they allow (the Nsight-free part of a profile).
#[derive(Debug, Clone)]
pub struct KernelResources {
    pub name: &'static str,
    /// Registers per thread.
    pub registers: i32,
    /// Static shared memory per block [bytes].
    pub shared_bytes: i32,
    /// Local memory per thread [bytes]: register spills and local arrays.
    pub local_bytes: i32,
    /// Blocks of `BLOCK` threads resident on one multiprocessor.
    pub blocks_per_sm: u32,
    /// Resident threads over the multiprocessor's maximum.
    pub occupancy: f64,
}

/// One copy of the fluid state.
struct State {
    pos: CudaSlice<[f32; 4]>,
    vel: CudaSlice<[f32; 3]>,
    acc: CudaSlice<[f32; 3]>,
    /// A continuity density (`physics::density`): the densities, sorted with the particles (the
    /// density pass writes `CudaSolver::rho`, copied back here). One element otherwise.
    rho: CudaSlice<f32>,
}

/// The state's density buffer names (`State::rho`).
const DENSITY_A: &str = "densities A (continuity state)";
const DENSITY_B: &str = "densities B (continuity state)";

/// The tile sums of each level of the prefix sum of `len` counters.
struct Scan {
    lens: Vec<usize>,
    sums: Vec<CudaSlice<u32>>,
}

/// Device allocations, with their sizes recorded and out-of-memory reported clearly.
struct Allocator {
    stream: Arc<CudaStream>,
    list: Vec<Allocation>,
}

impl Allocator {
    fn zeros<T: DeviceRepr + ValidAsZeroBits>(
        &mut self,
        name: &'static str,
        len: usize,
    ) -> Result<CudaSlice<T>, CudaError> {
        let bytes = len.max(1) * std::mem::size_of::<T>();
        let slice = self.stream.alloc_zeros::<T>(len.max(1)).map_err(|source| self.error(name, bytes, source))?;
        self.list.push(Allocation { name, bytes });
        Ok(slice)
    }

    fn upload<T: DeviceRepr + ValidAsZeroBits>(
        &mut self,
        name: &'static str,
        data: &[T],
    ) -> Result<CudaSlice<T>, CudaError> {
        self.upload_with_capacity(name, data, data.len())
    }

    /// A buffer of `capacity` elements that starts with `data`.
    fn upload_with_capacity<T: DeviceRepr + ValidAsZeroBits>(
        &mut self,
        name: &'static str,
        data: &[T],
        capacity: usize,
    ) -> Result<CudaSlice<T>, CudaError> {
        let mut slice = self.zeros(name, capacity.max(data.len()))?;
        if !data.is_empty() {
            let bytes = std::mem::size_of_val(data);
            self.stream
                .memcpy_htod(data, &mut slice.slice_mut(0..data.len()))
                .map_err(|source| self.error(name, bytes, source))?;
        }
        Ok(slice)
    }

    /// Forgets a temporary buffer (freed by its drop).
    fn release(&mut self, name: &'static str) {
        if let Some(i) = self.list.iter().position(|a| a.name == name) {
            self.list.remove(i);
        }
    }

    fn error(&self, name: &'static str, bytes: usize, source: DriverError) -> CudaError {
        if source.0 == sys::CUresult::CUDA_ERROR_OUT_OF_MEMORY {
            let (free, total) = super::free_memory(self.stream.context()).unwrap_or((0, 0));
            let allocated = self.list.iter().map(|a| a.bytes).sum();
            CudaError::OutOfMemory { what: name, bytes, allocated, free, total }
        } else {
            CudaError::Driver { what: format!("allocating {name} ({bytes} bytes)"), source }
        }
    }
}

/// The CUDA solver of one scene.
pub struct CudaSolver {
    stream: Arc<CudaStream>,
    device: String,
    functions: Vec<CudaFunction>,
    spec: Specialisation,
    params: StepParams,
    reduce_grid: u32,
    state: [State; 2],
    active: usize,
    rho: CudaSlice<f32>,
    neighbours: CudaSlice<u32>,
    cells: CudaSlice<u32>,
    /// The second cell table of an overlapped step (ghosts and arrivals).
    second: CudaSlice<u32>,
    /// The cell and slot scratch of an overlapped step's second sort, which runs after the
    /// interior's densities and neighbour counts are in `rho` and `neighbours` (the first sort's
    /// scratch) and must not overwrite them.
    second_cell_of: CudaSlice<f32>,
    second_slot_of: CudaSlice<u32>,
    scan: Scan,
    boundary: CudaSlice<[f32; 4]>,
    boundary_cells: CudaSlice<u32>,
    /// Extrapolated walls (`physics::wall`): (p_b, rho_b) per boundary particle, as float2.
    wall_state: CudaSlice<f32>,
    scalars: CudaSlice<Scalars>,
    /// `geometry::walls` of the scene (the leak probes).
    walls: CudaSlice<WallBox>,
    wall_count: i32,
    events: Vec<CudaEvent>,
    frame: ProbeFrame,
    report: StepReport,
    memory: Vec<Allocation>,
    sync_each_launch: bool,
    /// Fluid particles the buffers hold (`unpack` grows them by a quarter when exceeded).
    capacity: usize,
    /// Entries of the active state the next sort reads (the particles held, those the halo
    /// exchange dropped among them, then the arrivals) and the particles it keeps; both are
    /// `params.n` between steps of a run that is not decomposed.
    input: usize,
    sorted: usize,
    /// Fluid particles that are not ghosts (`backend::GHOST_BIT`).
    owned: usize,
    /// The cell region, for the table size when the buffers grow, and the hash (periodic wraps)
    /// for boundary particles set later.
    hash: BlockHash,
    grid: CellGrid,
    /// Decomposed runs: the halo buffers, made at the first exchange.
    halo: Option<HaloBuffers>,
    /// The step `begin_step` started: its dt, its interior, and whether the first part is queued.
    pending: Option<(f64, Option<Interior>, bool)>,
    ctx: Arc<CudaContext>,
}

/// Device and pinned host buffers of the halo exchange (kernels/halo.cu), and the events that
/// time its phases.
struct HaloBuffers {
    /// The cuts and the partner slot of every rank, as last uploaded (uploaded again when the
    /// route changes).
    route: Option<Route>,
    cuts: CudaSlice<f64>,
    slot: CudaSlice<u32>,
    /// Records per partner, then kept and kept-owned counts; reused for the extent keys.
    counts: CudaSlice<u32>,
    offsets: CudaSlice<u32>,
    fill: CudaSlice<u32>,
    /// The records, in the words of `Specialisation::records`.
    outbox: CudaSlice<u32>,
    inbox: CudaSlice<u32>,
    /// Page-locked host copies (not write-combined: the host reads them).
    host_out: PinnedHostSlice<u32>,
    host_in: PinnedHostSlice<u32>,
    histogram: CudaSlice<u32>,
    /// Records in the outbox, and owned particles kept by the last route.
    sent: usize,
    kept_owned: usize,
    /// The stream of the host copies, beside the kernels of an overlapped step.
    copy: Arc<CudaStream>,
    /// 0-1 pack, 1-2 d2h (2 on the copy stream), 3-4 h2d (the main stream waits for the copy
    /// stream's 6), 4-5 unpack.
    events: Vec<CudaEvent>,
    /// The events of this exchange were recorded and not read yet.
    pending: bool,
}

pub(crate) fn driver(what: impl Into<String>) -> impl FnOnce(DriverError) -> CudaError {
    let what = what.into();
    move |source| CudaError::Driver { what, source }
}

pub(crate) fn grid_for(n: usize) -> u32 {
    n.div_ceil(BLOCK as usize).max(1) as u32
}

pub(crate) fn config(grid: u32) -> LaunchConfig {
    LaunchConfig { grid_dim: (grid, 1, 1), block_dim: (BLOCK, 1, 1), shared_mem_bytes: 0 }
}

/// Launches `kernel` with the given arguments on the solver's stream. Every call site states why
/// its arguments match the kernel's parameters (`// SAFETY:`).
macro_rules! launch {
    ($solver:expr, $kernel:expr, $cfg:expr $(, $arg:expr)* $(,)?) => {{
        let kernel: Kernel = $kernel;
        let mut builder = $solver.stream.launch_builder(&$solver.functions[kernel as usize]);
        $( builder.arg($arg); )*
        // SAFETY: the caller's SAFETY comment: the arguments are, in order, of the types of the
        // kernel's parameters in kernels/*.cu, and every buffer holds at least the elements the
        // kernel indexes (n, n_boundary, cells + 1 or the scan lengths).
        let launched = unsafe { builder.launch($cfg) };
        launched.map(|_| ()).map_err(|source| CudaError::Launch { kernel: kernel.name(), source })?;
        if $solver.sync_each_launch {
            $solver.stream.synchronize().map_err(|source| CudaError::Launch { kernel: kernel.name(), source })?;
        }
    }};
}

impl CudaSolver {
    /// The solver for a scene with its initial lattice on GPU `ordinal`.
    pub fn new(scene: &Scene, ordinal: usize) -> Result<Self, CudaError> {
        Self::with_particles(scene, Particles::of_scene(scene), ordinal)
    }

    /// Compiles (or loads from the cache) the scene's kernels on GPU `ordinal`, uploads the given
    /// fluid particles (CPU twin: `cpu::build_from`), sorts the boundary, and computes the
    /// initial densities and accelerations.
    pub fn with_particles(scene: &Scene, particles: Particles, ordinal: usize) -> Result<Self, CudaError> {
        Self::in_region(scene, particles, Region::ALL, ordinal)
    }

    /// `with_particles` holding only the boundary particles in `region` (a rank's reach).
    pub fn in_region(scene: &Scene, particles: Particles, region: Region, ordinal: usize) -> Result<Self, CudaError> {
        super::require_libraries()?;
        let ctx = CudaContext::new(ordinal).map_err(|e| super::context_error(ordinal, e))?;
        // SAFETY: the solver orders its two streams itself: the main stream computes, the copy
        // stream of the halo exchange (`halo_buffers`) waits for recorded events, and a buffer it
        // writes is complete before it does (`try_staging`).
        unsafe { ctx.disable_event_tracking() };
        let stream = ctx.default_stream();
        let name = ctx.name().map_err(driver("reading the device name"))?;
        let (major, minor) = ctx.compute_capability().map_err(driver("reading the compute capability"))?;
        let sms = ctx
            .attribute(sys::CUdevice_attribute::CU_DEVICE_ATTRIBUTE_MULTIPROCESSOR_COUNT)
            .map_err(driver("reading the multiprocessor count"))?;
        let arch = nvrtc::arch_for(major, minor)?;
        // NVIDIA's Multi-Process Service: ranks sharing this GPU run their kernels side by side
        // instead of taking turns (time slices of the whole card); the placement line says which.
        let mps = ctx.attribute(sys::CUdevice_attribute::CU_DEVICE_ATTRIBUTE_MPS_ENABLED).is_ok_and(|on| on == 1);

        let (mut bpos, bvolume) = geometry::boundary_samples_in(scene, &region);
        // The kernels walk a boundary table when the scene has boundary particles, also on a rank
        // that holds none of them yet.
        let any_boundary = !bpos.is_empty() || (region != Region::ALL && geometry::count_boundary(scene) > 0);
        let spec = Specialisation::from_scene(scene, any_boundary);
        let cell = spec.cell_size();
        let periodic_bounds: [Option<(f32, f32)>; 3] = std::array::from_fn(|a| {
            let tank = scene.boundary.tank.as_ref().filter(|_| scene.boundary.periodic[a]);
            tank.map(|t| (t.min[a] as f32, t.max[a] as f32))
        });
        let hash = BlockHash::new(cell, periodic_bounds);
        let periodic = periodic_bounds.map(|b| b.map(|(lo, hi)| PeriodicAxis::new(lo, hi, cell)));

        let owned = particles.id.iter().filter(|&&i| !is_ghost(i)).count();
        let Particles { position: mut pos, velocity: vel, density, id, .. } = particles;
        assert!(
            vel.len() == pos.len() && density.len() == pos.len() && id.len() == pos.len(),
            "Particles: fields of unequal length"
        );
        for p in &mut pos {
            hash.wrap(p);
        }
        for p in &mut bpos {
            hash.wrap(p);
        }
        let n = pos.len();
        let capacity = n;
        let nb = bpos.len();
        if capacity >= u32::MAX as usize || nb >= u32::MAX as usize {
            return Err(CudaError::TooManyParticles { fluid: n, boundary: nb });
        }
        let all: Vec<[f32; 3]> = pos.iter().chain(bpos.iter()).copied().collect();
        let grid = CellGrid::new(&hash, periodic, &all, spec.cell_span);
        drop(all);
        let cell_mask = grid.table_mask(capacity);
        let boundary_cell_mask = grid.table_mask(nb);

        let functions = load_functions(&ctx, &spec, arch)?;

        let params = StepParams {
            n: n as u32,
            n_boundary: nb as u32,
            cell_mask,
            boundary_cell_mask,
            origin: grid.origin,
            stride_x: grid.stride_x,
            stride_y: grid.stride_y,
            flags: 0,
            dt: 0.0,
            half_dt: 0.0,
            period_blocks: periodic.map(|p| p.map_or(0, |a| a.blocks)),
            period_min: periodic.map(|p| p.map_or(0.0, |a| a.min)),
            period: periodic.map(|p| p.map_or(0.0, |a| a.period)),
            period_inv_block: periodic.map(|p| p.map_or(0.0, |a| a.inv_block)),
            sort_set: SORT_ALL,
            first_appended: n as u32,
            sort_base: 0,
            n_first: n as u32,
            second_cell_mask: 0,
            pass: PASS_ALL,
            density_lo: [f32::NEG_INFINITY; 3],
            density_hi: [f32::INFINITY; 3],
            force_lo: [f32::NEG_INFINITY; 3],
            force_hi: [f32::INFINITY; 3],
            wall_lo: [f32::NEG_INFINITY; 3],
            wall_hi: [f32::INFINITY; 3],
        };

        let mut alloc = Allocator { stream: stream.clone(), list: Vec::new() };
        let required = required_bytes(capacity, nb, cell_mask, boundary_cell_mask) + 4 * wall_state_len(&spec, nb);
        if let Ok((free, total)) = super::free_memory(&ctx) {
            if required + ALLOCATION_RESERVE > free {
                return Err(CudaError::OutOfMemory {
                    what: "the particle and cell buffers and 64 MiB of allocator reserve",
                    bytes: required + ALLOCATION_RESERVE,
                    allocated: 0,
                    free,
                    total,
                });
            }
        }
        let pos4: Vec<[f32; 4]> = pos.iter().zip(&id).map(|(p, &i)| [p[0], p[1], p[2], f32::from_bits(i)]).collect();
        drop((pos, id));
        let state_len = if spec.continuity { capacity } else { 0 };
        let state_a = State {
            pos: alloc.upload_with_capacity("positions A (float4, id in w)", &pos4, capacity)?,
            vel: alloc.upload_with_capacity("velocities A", &vel, capacity)?,
            acc: alloc.zeros("accelerations A", capacity)?,
            rho: if spec.continuity {
                alloc.upload_with_capacity(DENSITY_A, &density, capacity)?
            } else {
                alloc.zeros(DENSITY_A, 0)?
            },
        };
        drop((pos4, vel, density));
        let state_b = State {
            pos: alloc.zeros("positions B (float4, id in w)", capacity)?,
            vel: alloc.zeros("velocities B", capacity)?,
            acc: alloc.zeros("accelerations B", capacity)?,
            rho: alloc.zeros(DENSITY_B, state_len)?,
        };
        let rho = alloc.zeros("densities (cell scratch while sorting)", capacity)?;
        let neighbours = alloc.zeros("neighbour counts (slot scratch while sorting)", capacity)?;
        let cells = alloc.zeros("fluid cell table", cell_mask as usize + 2)?;
        let second = alloc.zeros("second cell table (ghosts and arrivals)", 2)?;
        let second_cell_of = alloc.zeros(SECOND_CELL_OF, 1)?;
        let second_slot_of = alloc.zeros(SECOND_SLOT_OF, 1)?;
        let scan = Scan::new(&mut alloc, (cell_mask as usize + 2).max(boundary_cell_mask as usize + 2))?;
        let boundary = alloc.zeros("boundary particles (float4, Psi in w)", nb)?;
        let boundary_cells = alloc.zeros("boundary cell table", boundary_cell_mask as usize + 2)?;
        let wall_state = alloc.zeros(WALL_STATE, wall_state_len(&spec, nb))?;
        let scalars = alloc.zeros("step scalars", 1)?;
        let wall_boxes = geometry::walls(scene);
        let walls = alloc.upload("wall regions", &wall_boxes)?;
        let events = (0..13)
            .map(|_| ctx.new_event(Some(sys::CUevent_flags::CU_EVENT_DEFAULT)))
            .collect::<Result<Vec<_>, _>>()
            .map_err(driver("creating timing events"))?;

        let mut solver = CudaSolver {
            stream,
            device: format!("{name} (GPU {ordinal}{})", if mps { crate::backend::MPS } else { "" }),
            functions,
            spec,
            params,
            reduce_grid: (sms.max(1) as u32) * 8,
            state: [state_a, state_b],
            active: 0,
            rho,
            neighbours,
            cells,
            second,
            second_cell_of,
            second_slot_of,
            scan,
            boundary,
            boundary_cells,
            wall_state,
            scalars,
            walls,
            wall_count: wall_boxes.len() as i32,
            events,
            frame: probe_frame(scene),
            report: StepReport::default(),
            memory: Vec::new(),
            sync_each_launch: std::env::var_os("SPH_CUDA_SYNC").is_some_and(|v| v != "0"),
            capacity,
            input: n,
            sorted: n,
            owned,
            hash,
            grid,
            halo: None,
            pending: None,
            ctx,
        };
        if nb > 0 {
            solver.init_boundary(&mut alloc, &bpos, &bvolume)?;
        }
        drop((bpos, bvolume));
        solver.memory = alloc.list;

        solver.sort_and_density(FLAG_COPY_ACCEL)?;
        solver.force()?;
        let scalars = solver.finish(0)?;
        let times = solver.phase_times(false)?;
        solver.report = solver.report_of(&scalars, times);
        Ok(solver)
    }

    /// Sorts the boundary particles into their cell table, with Psi_b = rho0 V_b in the w lane
    /// (the product the CPU computes).
    fn init_boundary(&mut self, alloc: &mut Allocator, bpos: &[[f32; 3]], volume: &[f32]) -> Result<(), CudaError> {
        let nb = bpos.len();
        let rho0 = self.spec.rest_density;
        let unsorted: Vec<[f32; 4]> = bpos.iter().zip(volume).map(|(p, &v)| [p[0], p[1], p[2], rho0 * v]).collect();
        let tmp = alloc.upload("boundary build: unsorted particles", &unsorted)?;
        drop(unsorted);
        let cell_of = alloc.zeros::<u32>("boundary build: cells", nb)?;
        let slot_of = alloc.zeros::<u32>("boundary build: slots", nb)?;
        let cfg = config(grid_for(nb));
        // SAFETY: count_boundary(StepParams, const float4*, unsigned*, unsigned*, unsigned*): tmp
        // has n_boundary float4s, the table boundary_cell_mask + 2 counters, the scratch n_boundary.
        launch!(self, Kernel::CountBoundary, cfg, &self.params, &tmp, &self.boundary_cells, &cell_of, &slot_of);
        let len = self.params.boundary_cell_mask as usize + 2;
        self.run_scan(Table::Boundary, len)?;
        // SAFETY: scatter_boundary(StepParams, const float4*, const unsigned*, const unsigned*,
        // const unsigned*, float4*): the starts cover every cell, the output n_boundary float4s.
        launch!(
            self,
            Kernel::ScatterBoundary,
            cfg,
            &self.params,
            &tmp,
            &self.boundary_cells,
            &cell_of,
            &slot_of,
            &self.boundary
        );
        self.sync("sorting the boundary particles")?;
        drop((tmp, cell_of, slot_of));
        for name in ["boundary build: unsorted particles", "boundary build: cells", "boundary build: slots"] {
            alloc.release(name);
        }
        Ok(())
    }

    /// Exclusive prefix sum of a cell table, in place.
    fn run_scan(&self, table: Table, len: usize) -> Result<(), CudaError> {
        let data = match table {
            Table::Fluid => &self.cells,
            Table::Second => &self.second,
            Table::Boundary => &self.boundary_cells,
        };
        let levels = self.scan.levels_for(len);
        let mut lens = vec![len];
        for k in 0..levels {
            lens.push(lens[k].div_ceil(SCAN_TILE));
        }
        for k in 0..levels {
            let (len_k, tiles) = (lens[k] as u32, lens[k + 1] as u32);
            let input = if k == 0 { data } else { &self.scan.sums[k - 1] };
            // SAFETY: scan_tiles(unsigned*, unsigned, unsigned*): `input` holds len_k counters,
            // sums[k] one total per tile (Scan::new sized every level for the longest table).
            launch!(self, Kernel::ScanTiles, config(tiles), input, &len_k, &self.scan.sums[k]);
        }
        for k in (0..levels.saturating_sub(1)).rev() {
            let (len_k, tiles) = (lens[k] as u32, lens[k + 1] as u32);
            let input = if k == 0 { data } else { &self.scan.sums[k - 1] };
            // SAFETY: scan_add(unsigned*, unsigned, const unsigned*): as for scan_tiles; sums[k]
            // now holds the exclusive offsets of the tiles of `input`.
            launch!(self, Kernel::ScanAdd, config(tiles), input, &len_k, &self.scan.sums[k]);
        }
        Ok(())
    }

    /// Count, scan and scatter of the particles of state `from` that `set` (`SORT_*`) selects
    /// into `table`, written to state `to` from index `base` (kick-drifted with
    /// `FLAG_KICK_DRIFT`); events `ev[0..4]` before, after the count, the scan, the scatter.
    fn sort_set(
        &mut self,
        set: u32,
        table: Table,
        base: usize,
        from: usize,
        to: usize,
        ev: [usize; 4],
    ) -> Result<(), CudaError> {
        self.params.n = self.input as u32;
        (self.params.sort_set, self.params.sort_base) = (set, base as u32);
        let cfg = config(grid_for(self.input));
        self.record(ev[0])?;
        let (cells, len) = match table {
            Table::Fluid => (&mut self.cells, self.params.cell_mask as usize + 2),
            Table::Second => (&mut self.second, self.params.second_cell_mask as usize + 2),
            Table::Boundary => unreachable!("the boundary is sorted by init_boundary"),
        };
        self.stream.memset_zeros(&mut cells.slice_mut(0..len)).map_err(driver("clearing a cell table"))?;
        let (cells, cell_of, slot_of) = match table {
            Table::Second => (&self.second, &self.second_cell_of, &self.second_slot_of),
            _ => (&self.cells, &self.rho, &self.neighbours),
        };
        // SAFETY: count_fluid(StepParams, const float4*, const float3*, const float3*, unsigned*,
        // unsigned*, unsigned*): state `from` has n = input entries, the table its mask + 2
        // counters, the cell and slot scratch n entries of 4 bytes (the density and neighbour
        // buffers, or the second sort's, sized by size_for).
        launch!(
            self,
            Kernel::CountFluid,
            cfg,
            &self.params,
            &self.state[from].pos,
            &self.state[from].vel,
            &self.state[from].acc,
            cells,
            cell_of,
            slot_of
        );
        self.record(ev[1])?;
        self.run_scan(table, len)?;
        self.record(ev[2])?;
        // SAFETY: scatter_fluid(StepParams, const float4*, const float3*, const float3*, const
        // float*, const unsigned*, const unsigned*, const unsigned*, float4*, float3*, float3*,
        // float*): `from` has n entries, `to` room for base + the selected ones (capacity >=
        // input), distinct buffers; the densities are read and written with
        // FLAG_DENSITY_STATE only, when both states hold capacity of them.
        launch!(
            self,
            Kernel::ScatterFluid,
            cfg,
            &self.params,
            &self.state[from].pos,
            &self.state[from].vel,
            &self.state[from].acc,
            &self.state[from].rho,
            cells,
            cell_of,
            slot_of,
            &self.state[to].pos,
            &self.state[to].vel,
            &self.state[to].acc,
            &self.state[to].rho
        );
        self.record(ev[3])
    }

    /// The density pass (`PASS_*`) over the first `n` particles of state `on`, then (extrapolated
    /// walls) the same pass of the boundary particles' pressures; event `ev` after.
    fn density_pass(&mut self, pass: u32, n: usize, on: usize, ev: usize) -> Result<(), CudaError> {
        (self.params.pass, self.params.n) = (pass, n as u32);
        // SAFETY: density(StepParams, const float4*, const float3*, const float*, const unsigned*,
        // const unsigned*, const float4*, const unsigned*, float*, unsigned*): the state's
        // positions, velocities and densities (read with SPH_CONTINUITY only, then n of them),
        // both fluid tables, the boundary and its table, n outputs.
        launch!(
            self,
            Kernel::Density,
            config(grid_for(n)),
            &self.params,
            &self.state[on].pos,
            &self.state[on].vel,
            &self.state[on].rho,
            &self.cells,
            &self.second,
            &self.boundary,
            &self.boundary_cells,
            &self.rho,
            &self.neighbours
        );
        if self.spec.wall_pressure && self.params.n_boundary > 0 {
            // SAFETY: wall_pressure(StepParams, const float4*, const float*, const unsigned*, const
            // unsigned*, const float4*, float2*): the state's positions and densities (n), both
            // fluid tables, the boundary (n_boundary) and 2 n_boundary floats.
            launch!(
                self,
                Kernel::WallPressure,
                config(grid_for(self.params.n_boundary as usize)),
                &self.params,
                &self.state[on].pos,
                &self.rho,
                &self.cells,
                &self.second,
                &self.boundary,
                &self.wall_state
            );
        }
        self.record(ev)
    }

    /// The force pass (`PASS_*`) over the first `n` particles of state `on`; event `ev` after.
    fn force_pass(&mut self, pass: u32, n: usize, on: usize, ev: usize) -> Result<(), CudaError> {
        (self.params.pass, self.params.n) = (pass, n as u32);
        // SAFETY: force(StepParams, const float4*, const float3*, const float*, const unsigned*,
        // const unsigned*, const float4*, const unsigned*, const float2*, float3*): the state and
        // densities, both fluid tables, the boundary, its table and its pressures (read with
        // SPH_WALL_PRESSURE only, then 2 n_boundary floats), n accelerations.
        launch!(
            self,
            Kernel::Force,
            config(grid_for(n)),
            &self.params,
            &self.state[on].pos,
            &self.state[on].vel,
            &self.rho,
            &self.cells,
            &self.second,
            &self.boundary,
            &self.boundary_cells,
            &self.wall_state,
            &self.state[on].acc
        );
        self.record(ev)
    }

    /// Hash, scan, scatter A -> B (with `flags`) in one table and density on B; B becomes
    /// active. Events 0..=4 mark the phases.
    fn sort_and_density(&mut self, flags: u32) -> Result<(), CudaError> {
        self.params.flags = flags | self.density_flag();
        let (a, b) = (self.active, 1 - self.active);
        self.sort_set(SORT_ALL, Table::Fluid, 0, a, b, [0, 1, 2, 3])?;
        self.params.n_first = self.sorted as u32;
        self.density_pass(PASS_ALL, self.sorted, b, 4)?;
        self.keep_densities(b)?;
        self.active = b;
        Ok(())
    }

    /// `FLAG_DENSITY_STATE` with a continuity density.
    fn density_flag(&self) -> u32 {
        if self.spec.continuity {
            FLAG_DENSITY_STATE
        } else {
            0
        }
    }

    /// A continuity density: the densities of the last pass become state `on`'s (once every
    /// density pass of the step has read the state's old ones).
    fn keep_densities(&mut self, on: usize) -> Result<(), CudaError> {
        if self.spec.continuity && self.sorted > 0 {
            let n = self.sorted;
            let s = &mut self.state[on];
            self.stream
                .memcpy_dtod(&self.rho.slice(0..n), &mut s.rho.slice_mut(0..n))
                .map_err(driver("keeping the continuity densities"))?;
        }
        Ok(())
    }

    /// The force pass on the active state (event 5 after it).
    fn force(&mut self) -> Result<(), CudaError> {
        self.force_pass(PASS_ALL, self.sorted, self.active, 5)
    }

    /// The phase times of the last step (after the scalars arrived): events 0..=6, and for an
    /// overlapped step its second part, 7..=12, then 6.
    fn phase_times(&self, overlapped: bool) -> Result<PhaseTimes, CudaError> {
        let one = PhaseTimes {
            hash: self.elapsed(0, 1)?,
            blocks: self.elapsed(1, 2)?,
            sort: self.elapsed(2, 3)?,
            density: self.elapsed(3, 4)?,
            force: self.elapsed(4, 5)?,
            ..PhaseTimes::default()
        };
        if !overlapped {
            return Ok(PhaseTimes { integrate: self.elapsed(5, 6)?, ..one });
        }
        Ok(one
            + PhaseTimes {
                hash: self.elapsed(7, 8)?,
                blocks: self.elapsed(8, 9)?,
                sort: self.elapsed(9, 10)?,
                density: self.elapsed(10, 11)?,
                force: self.elapsed(11, 12)?,
                integrate: self.elapsed(12, 6)?,
                ..PhaseTimes::default()
            })
    }

    /// `finish_step` on the active state with `flags`, then the scalars back to the host
    /// (event 6 after the kernel).
    fn finish(&mut self, flags: u32) -> Result<Scalars, CudaError> {
        self.params.flags = flags;
        self.params.n = self.sorted as u32;
        let s = &self.state[self.active];
        // SAFETY: reset_scalars(Scalars*): one Scalars struct.
        launch!(
            self,
            Kernel::ResetScalars,
            LaunchConfig { grid_dim: (1, 1, 1), block_dim: (1, 1, 1), shared_mem_bytes: 0 },
            &self.scalars
        );
        let grid = grid_for(self.params.n as usize).min(self.reduce_grid);
        // SAFETY: finish_step(StepParams, const float4*, float3*, const float3*, const float*, const
        // unsigned*, Scalars*): the active state, densities and counts (n each), one Scalars.
        launch!(
            self,
            Kernel::FinishStep,
            config(grid),
            &self.params,
            &s.pos,
            &s.vel,
            &s.acc,
            &self.rho,
            &self.neighbours,
            &self.scalars
        );
        self.record(6)?;
        self.read_scalars("reading the step reductions")
    }

    fn read_scalars(&self, what: &'static str) -> Result<Scalars, CudaError> {
        let mut host = [Scalars::default()];
        let failed = |source| CudaError::Execution { what, source };
        self.stream.memcpy_dtoh(&self.scalars, &mut host).map_err(failed)?;
        self.stream.synchronize().map_err(failed)?;
        Ok(host[0])
    }

    fn sync(&self, what: &'static str) -> Result<(), CudaError> {
        self.stream.synchronize().map_err(|source| CudaError::Execution { what, source })
    }

    fn record(&self, k: usize) -> Result<(), CudaError> {
        self.events[k].record(&self.stream).map_err(driver("recording a timing event"))
    }

    /// Seconds between two recorded events (waits for the later one).
    fn elapsed(&self, from: usize, to: usize) -> Result<f64, CudaError> {
        let ms = self.events[from].elapsed_ms(&self.events[to]).map_err(driver("reading a timing event"))?;
        Ok(ms as f64 * 1e-3)
    }

    fn report_of(&self, s: &Scalars, times: PhaseTimes) -> StepReport {
        let rho0 = self.spec.rest_density;
        let n = self.owned.max(1) as f64;
        let rho_max = from_ordered_key(s.max_density);
        StepReport {
            times,
            max_speed: (from_ordered_key(s.max_speed2) as f64).sqrt(),
            max_accel: (from_ordered_key(s.max_accel2) as f64).sqrt(),
            max_density_error: ((rho_max - rho0) / rho0).max(0.0) as f64,
            mean_neighbours: s.neighbours as f64 / n,
        }
    }

    /// One leapfrog step; on a guard violation, the rollback to the last good state.
    pub fn try_step(&mut self, dt: f64) -> Result<Result<StepReport, GuardViolation>, CudaError> {
        self.set_dt(dt);
        let last_good = self.active;
        self.sort_and_density(FLAG_KICK_DRIFT)?;
        self.force()?;
        let s = self.finish(FLAG_FINAL_KICK)?;
        self.conclude(&s, last_good, false)
    }

    fn set_dt(&mut self, dt: f64) {
        let dt = dt as f32;
        self.params.dt = dt;
        self.params.half_dt = 0.5 * dt;
    }

    /// The end of a step whose reductions are `s`: the report, or the guard's rollback to the
    /// last good state (the unsorted state `last_good` re-sorted in one table, no kick).
    fn conclude(
        &mut self,
        s: &Scalars,
        last_good: usize,
        overlapped: bool,
    ) -> Result<Result<StepReport, GuardViolation>, CudaError> {
        if s.violator != NO_VIOLATION {
            let violation = self.guard_detail(s.violator)?;
            self.active = last_good;
            self.set_dt(0.0);
            // Positions, velocities and accelerations are copied; no force pass, which would
            // recompute the accelerations from the last good velocities instead of the half-step
            // ones they came from.
            self.sort_and_density(FLAG_COPY_ACCEL)?;
            self.sync("rolling back to the last good state")?;
            self.input = self.sorted;
            return Ok(Err(violation));
        }
        self.input = self.sorted;
        let times = self.phase_times(overlapped)?;
        self.report = self.report_of(s, times);
        Ok(Ok(self.report))
    }

    /// The first part of an overlapped step, queued once `staging` knows what arrives: the kept
    /// owned particles kick-drifted and sorted into the first table of B, the densities and
    /// forces of the interior (events 0..=5).
    fn begin_overlapped(&mut self, dt: f64, interior: &Interior) -> Result<(), CudaError> {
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
    fn end_overlapped(&mut self) -> Result<Result<StepReport, GuardViolation>, CudaError> {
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
    fn size_for(&mut self, incoming: usize) -> Result<(), CudaError> {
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

    fn guard_detail(&mut self, violator: u32) -> Result<GuardViolation, CudaError> {
        let s = &self.state[self.active];
        // SAFETY: guard_detail(StepParams, const float4*, const float3*, const float3*, const float*,
        // Scalars*): the active state and densities (n each), the Scalars of finish_step.
        launch!(
            self,
            Kernel::GuardDetail,
            config(grid_for(self.params.n as usize)),
            &self.params,
            &s.pos,
            &s.vel,
            &s.acc,
            &self.rho,
            &self.scalars
        );
        let d = self.read_scalars("reading the guard violation")?;
        Ok(GuardViolation {
            particle: violator,
            quantity: quantity(d.quantity).unwrap_or(crate::backend::Quantity::Position),
            value: d.value as f64,
            limit: d.limit as f64,
        })
    }

    /// Host copy of the fluid state, in the device's current order.
    pub fn try_snapshot(&mut self) -> Result<Snapshot, CudaError> {
        let n = self.params.n as usize;
        let what = "copying the fluid state to the host";
        let scratch = &self.state[1 - self.active].vel;
        // SAFETY: pressure_field(StepParams, const float*, float*): n densities; the inactive
        // velocity buffer (3 n floats) is free between steps and holds the n pressures.
        launch!(self, Kernel::PressureField, config(grid_for(n)), &self.params, &self.rho, scratch);
        let s = &self.state[self.active];
        let pos4 = self.stream.clone_dtoh(&s.pos.slice(0..n)).map_err(driver(what))?;
        let velocity = self.stream.clone_dtoh(&s.vel.slice(0..n)).map_err(driver(what))?;
        let acceleration = self.stream.clone_dtoh(&s.acc.slice(0..n)).map_err(driver(what))?;
        let density = self.stream.clone_dtoh(&self.rho.slice(0..n)).map_err(driver(what))?;
        let neighbours = self.stream.clone_dtoh(&self.neighbours.slice(0..n)).map_err(driver(what))?;
        let pressure3 = self.stream.clone_dtoh(&scratch.slice(0..n.div_ceil(3))).map_err(driver(what))?;
        self.sync(what)?;
        let pressure: Vec<f32> = pressure3.iter().flatten().copied().take(n).collect();
        Ok(Snapshot {
            position: pos4.iter().take(n).map(|p| [p[0], p[1], p[2]]).collect(),
            velocity: velocity.into_iter().take(n).collect(),
            acceleration: acceleration.into_iter().take(n).collect(),
            density: density.into_iter().take(n).collect(),
            pressure,
            id: pos4.iter().take(n).map(|p| p[3].to_bits()).collect(),
            neighbours: neighbours.into_iter().take(n).collect(),
        })
    }

    /// The fluid positions (`try_snapshot`'s, without the other fields).
    pub fn try_positions(&mut self) -> Result<Vec<[f32; 3]>, CudaError> {
        let n = self.params.n as usize;
        let what = "copying the positions to the host";
        let pos4 = self.stream.clone_dtoh(&self.state[self.active].pos.slice(0..n)).map_err(driver(what))?;
        self.sync(what)?;
        Ok(pos4.iter().map(|p| [p[0], p[1], p[2]]).collect())
    }

    /// Samples the probes, in order.
    pub fn try_probe(&mut self, probes: &[Probe]) -> Result<Vec<f64>, CudaError> {
        let walls = if Probe::reads_walls(probes) { Some(self.wall_depths()?) } else { None };
        probes.iter().map(|p| self.probe_one(p, walls)).collect()
    }

    /// `wall_depths`: the owned fluid particles past the first wall layer, and the deepest
    /// depth in spacings (one pass for both leak probes).
    fn wall_depths(&mut self) -> Result<(f64, f64), CudaError> {
        let grid = grid_for(self.params.n as usize).min(self.reduce_grid);
        let one = LaunchConfig { grid_dim: (1, 1, 1), block_dim: (1, 1, 1), shared_mem_bytes: 0 };
        let s = &self.state[self.active];
        // SAFETY: reset_scalars(Scalars*): one Scalars struct.
        launch!(self, Kernel::ResetScalars, one, &self.scalars);
        // SAFETY: wall_depths(StepParams, const float4*, const WallBox*, int, float, Scalars*): n
        // positions, wall_count boxes of the same layout.
        launch!(
            self,
            Kernel::WallDepths,
            config(grid),
            &self.params,
            &s.pos,
            &self.walls,
            &self.wall_count,
            &self.frame.half_spacing,
            &self.scalars
        );
        let r = self.read_scalars("reading the wall depths")?;
        Ok((r.probe_sum, self.frame.in_spacings(from_ordered_key(r.probe_max))))
    }

    /// One probe; `walls` is `wall_depths` when a leak probe is among those sampled.
    fn probe_one(&mut self, probe: &Probe, walls: Option<(f64, f64)>) -> Result<f64, CudaError> {
        let n = self.params.n as usize;
        let grid = grid_for(n).min(self.reduce_grid);
        let fr = self.frame;
        let one = LaunchConfig { grid_dim: (1, 1, 1), block_dim: (1, 1, 1), shared_mem_bytes: 0 };
        let s = &self.state[self.active];
        match *probe {
            Probe::DensityError { .. } => return Ok(self.report.max_density_error),
            Probe::WaveGauge { at, length, threshold, .. } => {
                let line = fr.gauge_line(at, length);
                return Ok(fr.gauge_level(&line, &self.try_density_along(&line)?, threshold));
            }
            Probe::LeakedParticles { .. } | Probe::WallPenetration { .. } => {
                let (leaked, deepest) = walls.expect("try_probe samples the walls when a leak probe is asked");
                return Ok(if matches!(probe, Probe::LeakedParticles { .. }) { leaked } else { deepest });
            }
            Probe::SurgeFront { axis, .. } | Probe::WaterHeight { axis, .. } => {
                let (mode, at, half) = match *probe {
                    Probe::WaterHeight { at, width, .. } => (1i32, at as f32, 0.5 * width as f32),
                    _ => (0i32, 0.0f32, 0.0f32),
                };
                let (axis, up, up_sign) = (axis as i32, fr.up as i32, fr.up_sign);
                // SAFETY: reset_scalars(Scalars*): one Scalars struct.
                launch!(self, Kernel::ResetScalars, one, &self.scalars);
                // SAFETY: max_coordinate(StepParams, const float4*, const unsigned*, int, int,
                // float, float, int, float, Scalars*): n positions and counts; axis, up < 3.
                launch!(
                    self,
                    Kernel::MaxCoordinate,
                    config(grid),
                    &self.params,
                    &s.pos,
                    &self.neighbours,
                    &mode,
                    &axis,
                    &at,
                    &half,
                    &up,
                    &up_sign,
                    &self.scalars
                );
            }
            Probe::KineticEnergy { .. } => {
                // SAFETY: reset_scalars(Scalars*): one Scalars struct.
                launch!(self, Kernel::ResetScalars, one, &self.scalars);
                // SAFETY: kinetic_energy(StepParams, const float4*, const float3*, Scalars*): n
                // positions (for the ghost bit) and velocities.
                launch!(self, Kernel::KineticEnergy, config(grid), &self.params, &s.pos, &s.vel, &self.scalars);
            }
            Probe::PressureAt { at, .. } | Probe::VelocityAt { at, .. } => {
                let [x, y, z] = at.map(|c| c as f32);
                let what = match *probe {
                    Probe::VelocityAt { axis, .. } => Sampled::Velocity(axis),
                    _ => Sampled::Pressure,
                }
                .code();
                // SAFETY: reset_scalars(Scalars*): one Scalars struct.
                launch!(self, Kernel::ResetScalars, one, &self.scalars);
                let with_walls = u32::from(self.spec.wall_pressure && self.params.n_boundary > 0);
                // SAFETY: sample_at(StepParams, float, float, float, int, const float4*, const
                // float*, const float3*, const unsigned*, const unsigned*, const float4*, const
                // unsigned*, const float2*, unsigned, Scalars*): n positions, densities and
                // velocities, both fluid tables' cell starts, the boundary, its table and (read
                // for a pressure when with_walls) its 2 n_boundary pressures.
                launch!(
                    self,
                    Kernel::SampleAt,
                    config(1),
                    &self.params,
                    &x,
                    &y,
                    &z,
                    &what,
                    &s.pos,
                    &self.rho,
                    &s.vel,
                    &self.cells,
                    &self.second,
                    &self.boundary,
                    &self.boundary_cells,
                    &self.wall_state,
                    &with_walls,
                    &self.scalars
                );
            }
        }
        let r = self.read_scalars("reading a probe")?;
        Ok(match *probe {
            Probe::SurgeFront { .. } => (from_ordered_key(r.probe_max) + fr.half_spacing) as f64,
            Probe::WaterHeight { .. } => {
                let top = from_ordered_key(r.probe_max);
                if top.is_finite() {
                    (top + fr.half_spacing - fr.floor) as f64
                } else {
                    0.0
                }
            }
            Probe::KineticEnergy { .. } => r.probe_sum,
            Probe::PressureAt { .. } | Probe::VelocityAt { .. } => {
                if r.probe_weight > 0.0 {
                    r.probe_sum / r.probe_weight
                } else {
                    0.0
                }
            }
            Probe::DensityError { .. } => self.report.max_density_error,
            Probe::LeakedParticles { .. } | Probe::WallPenetration { .. } | Probe::WaveGauge { .. } => {
                unreachable!("answered above")
            }
        })
    }

    /// `Backend::density_along` (CPU twin: `cpu::CpuSolver::density_at` for each point).
    pub fn try_density_along(&mut self, line: &GaugeLine) -> Result<Vec<f64>, CudaError> {
        let what = "sampling a wave gauge";
        let mut out = self.stream.alloc_zeros::<f64>(line.count.max(1)).map_err(driver(what))?;
        let s = &self.state[self.active];
        let [x, y, z] = line.from;
        let up = line.up as i32;
        let with_boundary = u32::from(self.params.n_boundary > 0);
        // SAFETY: density_along(StepParams, float, float, float, int, float, const float4*,
        // const unsigned*, const unsigned*, const float4*, const unsigned*, unsigned, double*): n
        // positions, both fluid tables' cell starts, the boundary and its table, one double per
        // block (count blocks); up < 3.
        launch!(
            self,
            Kernel::DensityAlong,
            config(line.count as u32),
            &self.params,
            &x,
            &y,
            &z,
            &up,
            &line.step,
            &s.pos,
            &self.cells,
            &self.second,
            &self.boundary,
            &self.boundary_cells,
            &with_boundary,
            &mut out
        );
        let mut density = vec![0.0f64; line.count.max(1)];
        let failed = |source| CudaError::Execution { what, source };
        self.stream.memcpy_dtoh(&out, &mut density).map_err(failed)?;
        self.stream.synchronize().map_err(failed)?;
        density.truncate(line.count);
        Ok(density)
    }

    /// Page-locked host memory for `len` record words (cacheable, not write-combined: the host
    /// reads what the device writes).
    fn pinned(ctx: &Arc<CudaContext>, len: usize) -> Result<PinnedHostSlice<u32>, CudaError> {
        // SAFETY: the memory is only read after a device copy has filled it (staging, unpack).
        unsafe { ctx.alloc_pinned_with_flags::<u32>(len.max(1), 0) }
            .map_err(driver(format!("allocating {len} record words of page-locked host memory")))
    }

    /// The halo buffers, made at the first exchange.
    fn halo_buffers(&mut self) -> Result<&mut HaloBuffers, CudaError> {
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

    /// A device buffer of at least `len` elements in `slot` (regrown by a quarter, recorded as
    /// `name`, allocated and zeroed in the order of `stream`); whether it was made anew.
    fn ensure<T: DeviceRepr + ValidAsZeroBits>(
        stream: &Arc<CudaStream>,
        memory: &mut Vec<Allocation>,
        slot: &mut CudaSlice<T>,
        name: &'static str,
        len: usize,
    ) -> Result<bool, CudaError> {
        if slot.len() >= len {
            return Ok(false);
        }
        let mut alloc = Allocator { stream: stream.clone(), list: std::mem::take(memory) };
        alloc.release(name);
        let fresh = alloc.zeros(name, len + len / 4);
        *memory = alloc.list;
        *slot = fresh?;
        Ok(true)
    }

    /// Grows the particle buffers to `capacity`, keeping the active state's `input` entries.
    fn grow(&mut self, capacity: usize) -> Result<(), CudaError> {
        let what = "growing the particle buffers";
        let mut alloc = Allocator { stream: self.stream.clone(), list: std::mem::take(&mut self.memory) };
        for name in [
            "positions A (float4, id in w)",
            "velocities A",
            "accelerations A",
            "positions B (float4, id in w)",
            "velocities B",
            "accelerations B",
            DENSITY_A,
            DENSITY_B,
            "densities (cell scratch while sorting)",
            "neighbour counts (slot scratch while sorting)",
        ] {
            alloc.release(name);
        }
        let keep = self.input;
        let state_len = if self.spec.continuity { capacity } else { 0 };
        let mut a = State {
            pos: alloc.zeros("positions A (float4, id in w)", capacity)?,
            vel: alloc.zeros("velocities A", capacity)?,
            acc: alloc.zeros("accelerations A", capacity)?,
            rho: alloc.zeros(DENSITY_A, state_len)?,
        };
        let old = &self.state[self.active];
        if keep > 0 {
            self.stream.memcpy_dtod(&old.pos.slice(0..keep), &mut a.pos.slice_mut(0..keep)).map_err(driver(what))?;
            self.stream.memcpy_dtod(&old.vel.slice(0..keep), &mut a.vel.slice_mut(0..keep)).map_err(driver(what))?;
            self.stream.memcpy_dtod(&old.acc.slice(0..keep), &mut a.acc.slice_mut(0..keep)).map_err(driver(what))?;
            if self.spec.continuity {
                self.stream
                    .memcpy_dtod(&old.rho.slice(0..keep), &mut a.rho.slice_mut(0..keep))
                    .map_err(driver(what))?;
            }
        }
        self.sync(what)?;
        self.state = [
            a,
            State {
                pos: alloc.zeros("positions B (float4, id in w)", capacity)?,
                vel: alloc.zeros("velocities B", capacity)?,
                acc: alloc.zeros("accelerations B", capacity)?,
                rho: alloc.zeros(DENSITY_B, state_len)?,
            },
        ];
        self.active = 0;
        self.rho = alloc.zeros("densities (cell scratch while sorting)", capacity)?;
        self.neighbours = alloc.zeros("neighbour counts (slot scratch while sorting)", capacity)?;
        let mask = self.grid.table_mask(capacity);
        if mask != self.params.cell_mask {
            alloc.release("fluid cell table");
            self.cells = alloc.zeros("fluid cell table", mask as usize + 2)?;
            self.params.cell_mask = mask;
            let longest = (mask as usize + 2).max(self.params.boundary_cell_mask as usize + 2);
            if self.scan.lens[0] * SCAN_TILE < longest {
                for _ in 0..self.scan.sums.len() {
                    alloc.release("scan tile sums");
                }
                self.scan = Scan::new(&mut alloc, longest)?;
            }
        }
        self.memory = alloc.list;
        self.capacity = capacity;
        Ok(())
    }

    /// Replaces the boundary particles (CPU twin: `CpuSolver::init_boundary`): new buffers and
    /// table for them, sorted as at construction.
    pub fn try_set_boundary(&mut self, mut bpos: Vec<[f32; 3]>, volume: Vec<f32>) -> Result<(), CudaError> {
        for p in &mut bpos {
            self.hash.wrap(p);
        }
        let nb = bpos.len();
        if nb >= u32::MAX as usize {
            return Err(CudaError::TooManyParticles { fluid: self.params.n as usize, boundary: nb });
        }
        let mask = self.grid.table_mask(nb);
        let mut alloc = Allocator { stream: self.stream.clone(), list: std::mem::take(&mut self.memory) };
        alloc.release("boundary particles (float4, Psi in w)");
        alloc.release("boundary cell table");
        alloc.release(WALL_STATE);
        self.boundary = alloc.zeros("boundary particles (float4, Psi in w)", nb)?;
        self.boundary_cells = alloc.zeros("boundary cell table", mask as usize + 2)?;
        self.wall_state = alloc.zeros(WALL_STATE, wall_state_len(&self.spec, nb))?;
        self.params.n_boundary = nb as u32;
        self.params.boundary_cell_mask = mask;
        let longest = (self.params.cell_mask as usize + 2).max(mask as usize + 2);
        if self.scan.lens[0] * SCAN_TILE < longest {
            for _ in 0..self.scan.sums.len() {
                alloc.release("scan tile sums");
            }
            self.scan = Scan::new(&mut alloc, longest)?;
        }
        if nb > 0 {
            self.init_boundary(&mut alloc, &bpos, &volume)?;
        }
        self.memory = alloc.list;
        Ok(())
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
        let r = &state[*active];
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
        let mut b = stream.launch_builder(&functions[Kernel::RouteCount as usize]);
        b.arg(&route_params).arg(&h.cuts).arg(&h.slot).arg(&r.pos).arg(&h.counts);
        // SAFETY: route_count(RouteParams, const double*, const unsigned*, const float4*, unsigned*):
        // the cuts (sum of cut_count), a slot per rank, n positions, MAX_PARTNERS + 2 counters.
        unsafe { b.launch(cfg) }.map_err(|source| CudaError::Launch { kernel: Kernel::RouteCount.name(), source })?;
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
        let mut b = stream.launch_builder(&functions[Kernel::RoutePack as usize]);
        b.arg(&route_params).arg(&h.cuts).arg(&h.slot).arg(&r.pos).arg(&r.vel).arg(&r.acc).arg(&r.rho);
        b.arg(&h.offsets).arg(&h.fill).arg(&h.outbox);
        // SAFETY: route_pack(RouteParams, const double*, const unsigned*, float4*, const float3*,
        // const float3*, const float*, const unsigned*, unsigned*, float*): as route_count, with n
        // velocities and accelerations, n densities (read with SPH_RECORD_DENSITY only), the
        // partners' offsets and fill counters, an outbox of `total` records.
        unsafe { b.launch(cfg) }.map_err(|source| CudaError::Launch { kernel: Kernel::RoutePack.name(), source })?;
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
        let a = &state[*active];
        let (held, count) = (self.input as u32, len as u32);
        let mut b = stream.launch_builder(&functions[Kernel::UnpackRecords as usize]);
        b.arg(&held).arg(&count).arg(&h.inbox).arg(&a.pos).arg(&a.vel).arg(&a.acc).arg(&a.rho);
        // SAFETY: unpack_records(unsigned, unsigned, const float*, float4*, float3*, float3*,
        // float*): `len` records in the inbox; the active state has room for input + len (grown
        // above), its densities too with SPH_RECORD_DENSITY (a continuity density).
        unsafe { b.launch(config(grid_for(len))) }
            .map_err(|source| CudaError::Launch { kernel: Kernel::UnpackRecords.name(), source })?;
        h.events[5].record(stream).map_err(driver("recording a timing event"))?;
        self.owned = h.kept_owned + arrivals;
        self.input += len;
        self.sorted += len;
        Ok(())
    }

    /// The halo phases of the last exchange, from its events (after the step that followed it
    /// synchronised the stream).
    fn halo_times(&mut self) -> Result<HaloTimes, CudaError> {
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
        let (n, axis) = (params.n, axis as i32);
        let mut b = stream.launch_builder(&functions[Kernel::AxisExtent as usize]);
        b.arg(&n).arg(&axis).arg(&state[*active].pos).arg(&h.counts);
        // SAFETY: axis_extent(unsigned, int, const float4*, unsigned*): n positions, two keys.
        unsafe { b.launch(config(grid_for(n as usize).min(*reduce_grid))) }
            .map_err(|source| CudaError::Launch { kernel: Kernel::AxisExtent.name(), source })?;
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
        let (n, axis, scale, count) = (params.n, axis as i32, bins as f64 / (hi - lo), bins as u32);
        let mut b = stream.launch_builder(&functions[Kernel::AxisHistogram as usize]);
        b.arg(&n).arg(&axis).arg(&lo).arg(&scale).arg(&count).arg(&state[*active].pos).arg(&h.histogram);
        // SAFETY: axis_histogram(unsigned, int, double, double, unsigned, const float4*, unsigned*):
        // n positions, `bins` counters.
        unsafe { b.launch(config(grid_for(n as usize).min(*reduce_grid))) }
            .map_err(|source| CudaError::Launch { kernel: Kernel::AxisHistogram.name(), source })?;
        let counts = stream.clone_dtoh(&h.histogram.slice(0..bins)).map_err(driver(what))?;
        stream.synchronize().map_err(|source| CudaError::Execution { what, source })?;
        Ok(counts.into_iter().map(|c| c as f64).collect())
    }

    /// Every device buffer of the solver with its size (the CUDA context's own memory aside).
    pub fn memory(&self) -> &[Allocation] {
        &self.memory
    }

    /// Device bytes per fluid particle, every buffer counted.
    pub fn bytes_per_particle(&self) -> f64 {
        self.memory.iter().map(|a| a.bytes).sum::<usize>() as f64 / (self.params.n as f64).max(1.0)
    }

    /// Every kernel's resources and theoretical occupancy, in `Kernel` order.
    pub fn kernel_resources(&self) -> Result<Vec<KernelResources>, CudaError> {
        let what = "reading the kernels' attributes";
        let max_threads = self
            .stream
            .context()
            .attribute(sys::CUdevice_attribute::CU_DEVICE_ATTRIBUTE_MAX_THREADS_PER_MULTIPROCESSOR)
            .map_err(driver(what))?;
        Kernel::ALL
            .iter()
            .zip(&self.functions)
            .map(|(k, f)| {
                let blocks_per_sm =
                    f.occupancy_max_active_blocks_per_multiprocessor(BLOCK, 0, None).map_err(driver(what))?;
                Ok(KernelResources {
                    name: k.name(),
                    registers: f.num_regs().map_err(driver(what))?,
                    shared_bytes: f.shared_size_bytes().map_err(driver(what))?,
                    local_bytes: f.local_size_bytes().map_err(driver(what))?,
                    blocks_per_sm,
                    occupancy: (blocks_per_sm * BLOCK) as f64 / max_threads.max(1) as f64,
                })
            })
            .collect()
    }

    /// Cells of the fluid and boundary tables.
    pub fn table_cells(&self) -> (usize, usize) {
        (self.params.cell_mask as usize + 1, self.params.boundary_cell_mask as usize + 1)
    }
}

/// Which cell table a scan runs on.
#[derive(Debug, Clone, Copy)]
enum Table {
    Fluid,
    /// The ghosts and arrivals of an overlapped step.
    Second,
    Boundary,
}

impl Scan {
    /// Tile-sum buffers for tables of up to `len` counters.
    fn new(alloc: &mut Allocator, len: usize) -> Result<Self, CudaError> {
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
    fn levels_for(&self, len: usize) -> usize {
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

/// The names of the second sort's scratch allocations.
const SECOND_CELL_OF: &str = "second sort: cells (scratch)";
const SECOND_SLOT_OF: &str = "second sort: slots (scratch)";

/// The name of the boundary pressures' allocation.
const WALL_STATE: &str = "boundary pressures and densities (float2)";

/// The floats of the boundary pressures: two per boundary particle with extrapolated walls, none
/// (one, the allocator's minimum) with mirrored ones.
fn wall_state_len(spec: &Specialisation, nb: usize) -> usize {
    if spec.wall_pressure {
        2 * nb
    } else {
        0
    }
}

/// What the device's free memory must exceed the solver's bytes by. The stream-ordered pool that
/// cudarc allocates from takes device memory in pieces larger than the buffers, so what
/// `cuMemGetInfo` reports free is not what the pool can still hand out. Measured on an H100
/// (reports/gpu-memory): buffers refused half way with 8 MiB, and with 16.6 MiB (25 MB reported
/// free at the refusal), more than the buffers' bytes free. With this reserve a scene that does
/// not fit is refused before anything is allocated; it is 0.08 % of an 80 GB card.
const ALLOCATION_RESERVE: usize = 64 << 20;

/// Every device byte the solver allocates for n fluid and nb boundary particles (checked against
/// the free memory before allocating).
fn required_bytes(n: usize, nb: usize, cell_mask: u32, boundary_cell_mask: u32) -> usize {
    let state = 16 + 12 + 12;
    2 * state * n + 8 * n + 4 * (cell_mask as usize + 2) + 16 * nb + 4 * (boundary_cell_mask as usize + 2) + 24 * nb
}

/// Compiles or loads the scene's modules and resolves every kernel, in `Kernel` order.
fn load_functions(ctx: &Arc<CudaContext>, spec: &Specialisation, arch: i32) -> Result<Vec<CudaFunction>, CudaError> {
    let mut modules = Vec::new();
    for file in KernelFile::ALL {
        modules.push((file, nvrtc::load_module(ctx, file, spec, arch)?));
    }
    Kernel::ALL
        .iter()
        .map(|&k| {
            let module = &modules.iter().find(|(f, _)| *f == k.file()).expect("every file is loaded").1;
            module.load_function(k.name()).map_err(driver(format!(
                "loading kernel {} of kernels/{}",
                k.name(),
                k.file().file_name()
            )))
        })
        .collect()
}

impl Backend for CudaSolver {
    fn name(&self) -> &'static str {
        "cuda"
    }

    fn device(&self) -> String {
        self.device.clone()
    }

    fn fluid_particles(&self) -> usize {
        self.params.n as usize
    }

    fn boundary_particles(&self) -> usize {
        self.params.n_boundary as usize
    }

    fn report(&self) -> StepReport {
        self.report
    }

    fn step(&mut self, dt: f64) -> Result<StepReport, StepError> {
        match self.try_step(dt) {
            Ok(Ok(report)) => Ok(report),
            Ok(Err(violation)) => Err(StepError::Guard(violation)),
            Err(e) => Err(StepError::Backend(e.into())),
        }
    }

    /// `finish_step` without a kick: the guard's reductions of the current state.
    fn check_state(&mut self) -> Result<Option<GuardViolation>, BackendError> {
        let s = self.finish(0)?;
        if s.violator == NO_VIOLATION {
            return Ok(None);
        }
        Ok(Some(self.guard_detail(s.violator)?))
    }

    /// Panics with the `CudaError` when the device fails (`try_probe` returns it).
    fn probe(&mut self, probes: &[Probe]) -> Vec<f64> {
        self.try_probe(probes).unwrap_or_else(|e| panic!("sph: CUDA backend failed while sampling probes: {e}"))
    }

    /// Panics with the `CudaError` when the device fails (`try_density_along` returns it).
    fn density_along(&mut self, line: &GaugeLine) -> Vec<f64> {
        self.try_density_along(line)
            .unwrap_or_else(|e| panic!("sph: CUDA backend failed while sampling a wave gauge: {e}"))
    }

    /// Panics with the `CudaError` when the device fails (`try_snapshot` returns it).
    fn snapshot(&mut self) -> Snapshot {
        self.try_snapshot().unwrap_or_else(|e| panic!("sph: CUDA backend failed while copying the state: {e}"))
    }

    fn positions(&mut self) -> Vec<[f32; 3]> {
        self.try_positions().unwrap_or_else(|e| panic!("sph: CUDA backend failed while copying the positions: {e}"))
    }

    fn bytes_per_particle(&self) -> Option<f64> {
        Some(CudaSolver::bytes_per_particle(self))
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

impl std::fmt::Debug for CudaSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CudaSolver").field("device", &self.device).field("n", &self.params.n).finish()
    }
}
