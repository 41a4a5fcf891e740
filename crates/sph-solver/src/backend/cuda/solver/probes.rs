//! What `CudaSolver` reads back from the device besides the step: snapshots, positions, the
//! scene's probes and wave-gauge lines (CPU twins in `backend::cpu`).

use super::*;

/// The fluid positions where the solver keeps them, for a renderer on the same GPU: no copy to
/// the host and back.
pub struct DevicePositions<'a> {
    /// The owned particles' positions (float4, the id's bits in w), in the device's order.
    pub positions: CudaView<'a, [f32; 4]>,
    /// The solver's stream: work queued on it after the step sees the positions.
    pub stream: Arc<CudaStream>,
    /// The finite extent per axis (`try_extent`): the fluid's box.
    pub extent: [(f64, f64); 3],
}

impl CudaSolver {
    /// The positions on the device with their extent (one reduction per axis).
    pub fn try_device_positions(&mut self) -> Result<DevicePositions<'_>, CudaError> {
        let extent = [self.try_extent(0)?, self.try_extent(1)?, self.try_extent(2)?];
        let n = self.params.n as usize;
        Ok(DevicePositions { positions: self.state[self.active].pos.slice(0..n), stream: self.stream.clone(), extent })
    }

    /// Host copy of the fluid state, in the device's current order.
    pub fn try_snapshot(&mut self) -> Result<Snapshot, CudaError> {
        let n = self.params.n as usize;
        let what = "copying the fluid state to the host";
        let mut l = Launch::new(&self.stream, &self.functions);
        let args =
            PressureFieldArgs { rho: l.read(&self.rho), out: l.write(&mut self.state[1 - self.active].vel).cast() };
        // SAFETY: n densities; the inactive velocity buffer (3 n floats) is free between steps and
        // holds the n pressures.
        launch!(self, l, config(grid_for(n)), &self.params, args);
        let scratch = &self.state[1 - self.active].vel;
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
    pub(super) fn wall_depths(&mut self) -> Result<(f64, f64), CudaError> {
        let grid = grid_for(self.params.n as usize).min(self.reduce_grid);
        self.reset_scalars()?;
        let mut l = Launch::new(&self.stream, &self.functions);
        let args = WallDepthsArgs {
            pos: l.read(&self.state[self.active].pos),
            walls: l.read(&self.walls),
            n_walls: self.wall_count,
            leak: self.frame.half_spacing,
            out: l.write(&mut self.scalars),
        };
        // SAFETY: n positions, wall_count boxes.
        launch!(self, l, config(grid), &self.params, args);
        let r = self.read_scalars("reading the wall depths")?;
        Ok((r.probe_sum, self.frame.in_spacings(from_ordered_key(r.probe_max))))
    }

    /// One probe; `walls` is `wall_depths` when a leak probe is among those sampled.
    pub(super) fn probe_one(&mut self, probe: &Probe, walls: Option<(f64, f64)>) -> Result<f64, CudaError> {
        let n = self.params.n as usize;
        let grid = grid_for(n).min(self.reduce_grid);
        let fr = self.frame;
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
                self.reset_scalars()?;
                let mut l = Launch::new(&self.stream, &self.functions);
                let args = MaxCoordinateArgs {
                    pos: l.read(&self.state[self.active].pos),
                    neighbours: l.read(&self.neighbours),
                    mode,
                    axis: axis as i32,
                    at,
                    half,
                    up: fr.up as i32,
                    up_sign: fr.up_sign,
                    out: l.write(&mut self.scalars),
                };
                // SAFETY: n positions and counts; axis, up < 3.
                launch!(self, l, config(grid), &self.params, args);
            }
            Probe::KineticEnergy { .. } => {
                self.reset_scalars()?;
                let s = &self.state[self.active];
                let mut l = Launch::new(&self.stream, &self.functions);
                let args =
                    KineticEnergyArgs { pos: l.read(&s.pos), vel: l.read(&s.vel), out: l.write(&mut self.scalars) };
                // SAFETY: n positions (for the ghost bit) and velocities.
                launch!(self, l, config(grid), &self.params, args);
            }
            Probe::PressureAt { at, .. } | Probe::VelocityAt { at, .. } => {
                let [x, y, z] = at.map(|c| c as f32);
                let what = match *probe {
                    Probe::VelocityAt { axis, .. } => Sampled::Velocity(axis),
                    _ => Sampled::Pressure,
                }
                .code();
                self.reset_scalars()?;
                let s = &self.state[self.active];
                let mut l = Launch::new(&self.stream, &self.functions);
                let args = SampleAtArgs {
                    x,
                    y,
                    z,
                    what,
                    pos: l.read(&s.pos),
                    rho: l.read(&self.rho),
                    vel: l.read(&s.vel),
                    start: l.read(&self.cells),
                    second: l.read(&self.second),
                    boundary: l.read(&self.boundary),
                    boundary_start: l.read(&self.boundary_cells),
                    wall: l.read(&self.wall_state).cast(),
                    with_walls: u32::from(self.spec.wall_pressure && self.params.n_boundary > 0),
                    out: l.write(&mut self.scalars),
                };
                // SAFETY: n positions, densities and velocities, the tables their masks + 2
                // counters, the boundary n_boundary particles and (read for a pressure when
                // with_walls) as many float2 pressures.
                launch!(self, l, config(1), &self.params, args);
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
        let [x, y, z] = line.from;
        let mut l = Launch::new(&self.stream, &self.functions);
        let args = DensityAlongArgs {
            x,
            y,
            z,
            up: line.up as i32,
            step: line.step,
            pos: l.read(&self.state[self.active].pos),
            start: l.read(&self.cells),
            second: l.read(&self.second),
            boundary: l.read(&self.boundary),
            boundary_start: l.read(&self.boundary_cells),
            with_boundary: u32::from(self.params.n_boundary > 0),
            out: l.write(&mut out),
        };
        // SAFETY: n positions, the tables their masks + 2 counters, the boundary n_boundary
        // particles, one double per block (count blocks); up < 3.
        launch!(self, l, config(line.count as u32), &self.params, args);
        let mut density = vec![0.0f64; line.count.max(1)];
        let failed = |source| CudaError::Execution { what, source };
        self.stream.memcpy_dtoh(&out, &mut density).map_err(failed)?;
        self.stream.synchronize().map_err(failed)?;
        density.truncate(line.count);
        Ok(density)
    }
}
