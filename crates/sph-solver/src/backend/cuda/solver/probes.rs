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
    pub(super) fn wall_depths(&mut self) -> Result<(f64, f64), CudaError> {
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
    pub(super) fn probe_one(&mut self, probe: &Probe, walls: Option<(f64, f64)>) -> Result<f64, CudaError> {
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
}
