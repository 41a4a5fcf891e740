//! The renderer on a CUDA GPU (kernels/render.cu): the same density volume, march, bisection,
//! Fresnel split and environment as the CPU renderer (`volume`, `trace`, `environment`), each
//! device function the twin of its Rust function, for one rank. The module is compiled (NVRTC,
//! cached like the solver's) only when a scene renders on the GPU.
//!
//! Per image: the particles (the solver's own device buffer during a run on this GPU, uploaded
//! otherwise) are scattered into the node grid (atomic adds), each brick's node range reduced,
//! and one thread per pixel traces its rays on an explicit stack and writes the pixel's 8-bit
//! sRGB; only the image comes back.

use std::sync::Arc;
use std::time::Instant;

use cudarc::driver::{CudaContext, CudaSlice, CudaStream, CudaView, LaunchConfig};

use super::camera::Camera;
use super::trace::Optics;
use super::vec3::V3;
use crate::backend::cuda::args::{Functions, Launch, RenderBricksArgs, RenderScatterArgs, RenderTraceArgs};
use crate::backend::cuda::config::Specialisation;
use crate::backend::cuda::kernels::{RenderKernel, RENDER};
use crate::backend::cuda::params::RenderParams;
use crate::backend::cuda::{self, context_error, driver, grid_for, nvrtc, require_libraries, CudaError};
use crate::scene::{RenderMode, Scene};

/// `RenderParams::mode` of ray tracing (CUDA twin: `RENDER_RAYTRACE`).
pub const MODE_RAYTRACE: u32 = 0;
/// `RenderParams::mode` of diffuse shading (CUDA twin: `RENDER_DIFFUSE`).
pub const MODE_DIFFUSE: u32 = 1;
/// The largest `render depth` the device stack holds (the schema's bound; CUDA twin:
/// `RENDER_STACK` - 1).
pub const MAX_DEPTH: u32 = 8;

/// Device buffers, grown as images need and kept between images.
#[derive(Default)]
struct Buffers {
    positions: Option<CudaSlice<[f32; 4]>>,
    values: Option<CudaSlice<f32>>,
    ranges: Option<CudaSlice<f32>>,
    solids: Option<CudaSlice<f32>>,
    rgb: Option<CudaSlice<u8>>,
}

/// The renderer's module on one GPU.
pub struct GpuRenderer {
    stream: Arc<CudaStream>,
    functions: Functions<RenderKernel>,
    /// The generated headers the module was compiled with (the scene's smoothing kernel).
    compiled_for: crate::backend::cuda::config::Headers,
    buffers: Buffers,
    device: String,
}

/// What one image cost on the GPU \[s\]: the particles' upload and the volume (scatter and
/// bricks), and the tracing with the image's download.
#[derive(Debug, Clone, Copy, Default)]
pub struct GpuTimes {
    pub volume: f64,
    pub trace: f64,
}

/// The particles of an image: host positions (uploaded), or a device buffer of positions on the
/// renderer's GPU (float4, w unread), such as the solver's.
pub enum GpuParticles<'a> {
    Host(&'a [V3]),
    Device(&'a CudaView<'a, [f32; 4]>),
}

impl GpuParticles<'_> {
    /// How many particles.
    pub fn len(&self) -> usize {
        match self {
            GpuParticles::Host(held) => held.len(),
            GpuParticles::Device(view) => view.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One thread per item, in blocks of `config::BLOCK`.
fn launch_config(items: usize) -> LaunchConfig {
    cuda::launch_config(grid_for(items))
}

/// `slot` holding at least `len` elements (reallocated, not copied, when smaller).
fn ensure<'a, T: cudarc::driver::DeviceRepr + cudarc::driver::ValidAsZeroBits>(
    stream: &Arc<CudaStream>,
    slot: &'a mut Option<CudaSlice<T>>,
    len: usize,
    what: &'static str,
) -> Result<&'a mut CudaSlice<T>, CudaError> {
    if slot.as_ref().is_none_or(|s| s.len() < len) {
        *slot = None;
        let bytes = len.max(1) * size_of::<T>();
        let (free, total) = cuda::free_memory(stream.context()).unwrap_or((usize::MAX, 0));
        if bytes > free {
            return Err(CudaError::RenderMemory { what, bytes, free, total });
        }
        let fresh = stream.alloc_zeros::<T>(len.max(1)).map_err(|_| {
            let (free, total) = cuda::free_memory(stream.context()).unwrap_or((0, 0));
            CudaError::RenderMemory { what, bytes, free, total }
        })?;
        *slot = Some(fresh);
    }
    Ok(slot.as_mut().expect("allocated above"))
}

impl GpuRenderer {
    /// The renderer for `scene` on GPU `ordinal` (kernels/render.cu compiled with its smoothing
    /// kernel, or taken from the cache).
    pub fn new(scene: &Scene, ordinal: usize) -> Result<GpuRenderer, CudaError> {
        require_libraries()?;
        let ctx = CudaContext::new(ordinal).map_err(|e| context_error(ordinal, e))?;
        Self::on_stream(scene, ctx.default_stream())
    }

    /// The renderer for `scene` queueing its work on `stream` (a solver's: its images see its
    /// state in order, from its buffers).
    pub fn on_stream(scene: &Scene, stream: Arc<CudaStream>) -> Result<GpuRenderer, CudaError> {
        let device = stream.context().name().map_err(driver("reading the device name"))?;
        let mut renderer = GpuRenderer {
            stream,
            functions: Functions::new(Vec::new()),
            compiled_for: Default::default(),
            buffers: Buffers::default(),
            device,
        };
        renderer.load(scene)?;
        Ok(renderer)
    }

    /// The device's name.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// Loads the module for the scene's smoothing kernel, unless it is the one loaded.
    fn load(&mut self, scene: &Scene) -> Result<(), CudaError> {
        let spec = Specialisation::from_scene(scene, false);
        let headers = spec.headers(RENDER.groups);
        if !self.functions.is_empty() && headers == self.compiled_for {
            return Ok(());
        }
        let ctx = self.stream.context();
        let (major, minor) = ctx.compute_capability().map_err(driver("reading the compute capability"))?;
        let arch = nvrtc::arch_for(major, minor)?;
        let module = nvrtc::load_module(ctx, RENDER, &spec, arch)?;
        self.functions = Functions::new(
            RenderKernel::ALL
                .iter()
                .map(|k| module.load_function(k.name()).map_err(driver("loading a kernel of kernels/render.cu")))
                .collect::<Result<_, _>>()?,
        );
        self.compiled_for = headers;
        Ok(())
    }

    /// The 8-bit sRGB pixels (row-major, top row first) of `particles` (those the volume may
    /// need; the scatter skips any farther than the support from it) seen by `camera` with
    /// `optics`, on the volume lattice's nodes (first node and
    /// nodes per axis, `volume::lattice`) `voxel` apart; and what it cost.
    #[allow(clippy::too_many_arguments)]
    pub fn render(
        &mut self,
        scene: &Scene,
        mode: RenderMode,
        depth: u32,
        particles: GpuParticles,
        lattice: ([i64; 3], [usize; 3]),
        voxel: f32,
        optics: &Optics,
        camera: &Camera,
    ) -> Result<(Vec<u8>, GpuTimes), CudaError> {
        self.load(scene)?;
        let started = Instant::now();
        let n = particles.len();
        let params = params(scene, mode, depth.min(MAX_DEPTH), n, (lattice, voxel), optics, camera);
        let nodes = params.dims.iter().map(|&d| d as usize).product::<usize>();
        let bricks = params.bricks.iter().map(|&b| b as usize).product::<usize>();
        let pixels = (params.width * params.height) as usize;
        let solids: Vec<f32> = optics.env.solids().iter().flat_map(|(lo, hi)| lo.iter().chain(hi).copied()).collect();
        let stream = self.stream.clone();
        let b = &mut self.buffers;
        let uploaded;
        let positions = match particles {
            GpuParticles::Device(view) => view,
            GpuParticles::Host(held) => {
                let four: Vec<[f32; 4]> = held.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
                let buffer = ensure(&stream, &mut b.positions, n, "the render's particle positions")?;
                stream.memcpy_htod(&four, buffer).map_err(driver("uploading the particles to render"))?;
                uploaded = buffer.slice(0..n);
                &uploaded
            }
        };
        let values = ensure(&stream, &mut b.values, nodes, "the render's density volume")?;
        stream.memset_zeros(values).map_err(driver("clearing the density volume"))?;
        let ranges = ensure(&stream, &mut b.ranges, 2 * bricks, "the render's brick ranges")?;
        let solid_buffer = ensure(&stream, &mut b.solids, solids.len(), "the render's solids")?;
        if !solids.is_empty() {
            stream.memcpy_htod(&solids, solid_buffer).map_err(driver("uploading the solids"))?;
        }
        let rgb = ensure(&stream, &mut b.rgb, 3 * pixels, "the rendered image")?;
        let f = &self.functions;
        if n > 0 {
            let mut l = Launch::new(&stream, f);
            let args = RenderScatterArgs { positions: l.read(positions), values: l.write(&mut *values) };
            // SAFETY: `positions` is a view of n; `values` holds at least the dims product of
            // nodes.
            unsafe { l.launch(launch_config(n), &params, args) }?;
        }
        let mut l = Launch::new(&stream, f);
        let args = RenderBricksArgs { values: l.read(&*values), ranges: l.write(&mut *ranges).cast() };
        // SAFETY: the nodes as above; `ranges` holds 2 floats (a float2) per brick.
        unsafe { l.launch(launch_config(bricks), &params, args) }?;
        stream.synchronize().map_err(|source| CudaError::Execution { what: "building the density volume", source })?;
        let volume = started.elapsed().as_secs_f64();
        let mut l = Launch::new(&stream, f);
        let args = RenderTraceArgs {
            values: l.read(&*values),
            ranges: l.read(&*ranges).cast(),
            solids: l.read(&*solid_buffer),
            rgb: l.write(&mut *rgb),
        };
        // SAFETY: the volume and bricks above, 6 floats per solid (params.solids of them), 3
        // bytes per pixel of width x height.
        unsafe { l.launch(launch_config(pixels), &params, args) }?;
        let image = stream
            .clone_dtoh(&rgb.slice(..3 * pixels))
            .map_err(|source| CudaError::Execution { what: "tracing the image", source })?;
        Ok((image, GpuTimes { volume, trace: started.elapsed().as_secs_f64() - volume }))
    }
}

/// The launch parameters of one image, from the CPU renderer's own settings.
fn params(
    scene: &Scene,
    mode: RenderMode,
    depth: u32,
    particles: usize,
    ((first, dims), voxel): (([i64; 3], [usize; 3]), f32),
    optics: &Optics,
    camera: &Camera,
) -> RenderParams {
    let (forward, right, up, tan_half) = camera.basis();
    let support = scene.fluid.kernel_radius as f32;
    let env = optics.env;
    let (up_axis, up_sign) = env.up();
    let tank = env.tank_faces();
    let (march_min, march_max) = optics.march_box.unwrap_or(([0.0; 3], [0.0; 3]));
    RenderParams {
        first: first.map(|f| f as i32),
        dims: dims.map(|d| d as u32),
        bricks: super::volume::bricks(dims).map(|b| b as u32),
        voxel,
        inv_voxel: 1.0 / voxel,
        n: particles as u32,
        mass: scene.fluid.mass as f32,
        support,
        support2: support * support,
        eye: camera.eye,
        forward,
        right,
        up,
        tan_half,
        width: camera.width(),
        height: camera.height(),
        has_fluid: optics.march_box.is_some() as u32,
        march_min,
        march_max,
        threshold: optics.threshold,
        dt: optics.dt,
        refractive_index: optics.refractive_index,
        colour: optics.colour,
        absorption_length: optics.absorption_length,
        depth,
        mode: match mode {
            RenderMode::Raytrace => MODE_RAYTRACE,
            RenderMode::Diffuse => MODE_DIFFUSE,
        },
        up_axis: up_axis as u32,
        up_sign,
        light: env.light,
        has_tank: tank.is_some() as u32,
        tank_min: tank.map_or([0.0; 3], |t| t.min),
        tank_max: tank.map_or([0.0; 3], |t| t.max),
        closed: tank.map_or(0, |t| t.closed),
        floor_face: tank.map_or(0, |t| t.floor as u32),
        square: tank.map_or(1.0, |t| t.square),
        solids: env.solids().len() as u32,
    }
}
