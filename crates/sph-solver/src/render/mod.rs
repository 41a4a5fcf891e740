//! Images of the fluid (the seed report's section 3.3, distributed further than the seed went):
//! the SPH density on a grid (`volume`), its iso-surface at the scene's threshold found by ray
//! marching from a pinhole camera (`camera`, `trace`), in an environment drawn from the scene's
//! boundary geometry (`environment`), written as PNG (`image`).
//!
//! Across ranks each rank builds the volume of its own subdomain, with the particles of the
//! other ranks within reach of it (a halo of positions exchanged here), so that the surfaces
//! meet at the cuts, and rank 0 composites:
//! - `diffuse`: sort-last depth compositing — every rank marches its part of each primary ray
//!   and sends its first hit (depth and colour); rank 0 keeps the nearest per pixel;
//! - `raytrace`: rays that leave a rank's subdomain are handed, with their whole state, to the
//!   owner in batches (one message round per batch) until every ray has ended; each rank
//!   accumulates the light of the rays that ended on it, and rank 0 sums the pixels.
//!
//! Every sample a rank takes is the one a single rank takes, so the composite is the single-rank
//! image; only the order in which a pixel's light adds up differs (in f64), below what 8 bits show.
//! `replay` renders the saved frames of a finished run (`sph render`).

pub mod camera;
pub mod environment;
pub mod gpu;
pub mod image;
pub mod replay;
pub mod trace;
pub mod vec3;
pub mod volume;

use std::path::{Path, PathBuf};
use std::time::Instant;

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;

use crate::backend::cuda::DevicePositions;
use crate::backend::halo::Layout;
use crate::backend::Backend;
use crate::comm::{Communicator, Single};
use crate::physics::kernels::{CubicSpline, Muller2003, WendlandC2};
use crate::scene::geometry::Region;
use crate::scene::{KernelKind, Render, RenderMode, Scene};
pub use camera::Camera;
use environment::Environment;
pub use gpu::{GpuParticles, GpuRenderer};
pub use image::{psnr, Animation, Image};
use trace::{March, Optics, Partition, Ray, Traced, Tracer};
use vec3::V3;
use volume::Volume;

/// Absorption: white light becomes the fluid colour over this many kernel radii.
const ABSORPTION_RADII: f32 = 8.0;
/// Rays per parallel task.
const RAYS_PER_TASK: usize = 256;

/// Rendering failed.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "the density volume would have {nodes} nodes (voxel {voxel} m), more than {} on one rank; give a \
         larger `render voxel=`, or more ranks",
        volume::MAX_NODES
    )]
    VolumeTooLarge { nodes: u64, voxel: f64 },
    #[error("another rank's density volume is too large (its own error says why); every rank stops")]
    OtherRank,
    #[error("cannot write {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("PNG {path}: {message}")]
    Png { path: PathBuf, message: String },
    #[error("the GPU renderer failed: {0}")]
    Cuda(#[from] crate::backend::cuda::CudaError),
}

/// What one image cost.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stats {
    /// Ray segments followed on this rank (raytrace: a ray handed on counts once per rank;
    /// diffuse: the primary rays that cross this rank's subdomain); not counted on the GPU.
    pub segments: u64,
    /// Rays this rank handed to other ranks.
    pub forwarded: u64,
    /// Message rounds of the ray hand-over (raytrace), 1 for the depth composite (diffuse).
    pub rounds: u32,
    /// Particles in this rank's volume (its own and the halo).
    pub particles: u64,
    /// Wall time of the density volume (on the GPU: the particles' upload, the scatter and the
    /// bricks) \[s\].
    pub volume_seconds: f64,
    /// Wall time of the rays: tracing, the hand-over and compositing (on the GPU: tracing and
    /// the image's download) \[s\].
    pub trace_seconds: f64,
    /// Whether the GPU rendered it.
    pub gpu: bool,
}

/// An image (on rank 0) and what it cost this rank.
#[derive(Debug)]
pub struct Rendered {
    pub image: Option<Image>,
    pub stats: Stats,
}

/// The smallest box holding both (empty boxes have min > max).
fn intersect(a: &Region, b: &Region) -> Region {
    Region {
        min: std::array::from_fn(|i| a.min[i].max(b.min[i])),
        max: std::array::from_fn(|i| a.max[i].min(b.max[i])),
    }
}

/// Where the image shows fluid: the tank, with its walls and a kernel radius behind each closed
/// face and, past an open face, as much again as the tank is wide along that axis (a splash);
/// everywhere without a tank. A particle that leaked through a wall and flew far would otherwise
/// stretch the density volume past what fits: 31 such particles of a 3D dam break asked for
/// 1.1e9 nodes.
fn in_view(scene: &Scene) -> Region {
    let Some(tank) = &scene.boundary.tank else { return Region::ALL };
    let wall = scene.boundary.layers as f64 * scene.fluid.spacing + scene.fluid.kernel_radius;
    let beyond = |face: usize| {
        let a = face / 2;
        if tank.open[face] {
            tank.max[a] - tank.min[a]
        } else {
            wall
        }
    };
    Region {
        min: std::array::from_fn(|a| tank.min[a] - beyond(2 * a)),
        max: std::array::from_fn(|a| tank.max[a] + beyond(2 * a + 1)),
    }
}

/// The rendered frames' PNG compression: a 1920 x 1080 frame took 47-196 ms to write with
/// `Best` (reports/render-gallery, H100 machine), 10 to 50 times what the GPU took to render it.
pub const FRAME_COMPRESSION: png::Compression = png::Compression::Fast;

fn holds(region: &Region, p: &V3) -> bool {
    (0..3).all(|a| region.holds(a, p[a]))
}

/// What every rank of an image agrees on before it renders: each rank's volume region (the
/// march box around the fluid, cut to its subdomain and grown by what a sample reaches), this
/// rank's node lattice, the camera and the environment.
struct Plan {
    /// The volume region of each rank.
    regions: Vec<Region>,
    /// This rank's lattice: first node and nodes per axis (`volume::lattice`).
    lattice: ([i64; 3], [usize; 3]),
    voxel: f32,
    /// The march step: half a voxel \[m\].
    dt: f32,
    /// How far past a volume region its particles reach it (support + a voxel) \[m\].
    reach: f64,
    /// The box rays march in (`None` without fluid).
    march_box: Option<(V3, V3)>,
    env: Environment,
    camera: Camera,
}

impl Plan {
    /// The plan of an image of the fluid in `fluid` (the box over every rank). A collective: a
    /// volume too large on any rank is an error on every rank.
    fn new(
        scene: &Scene,
        settings: &Render,
        fluid: Region,
        comm: &dyn Communicator,
        layout: Option<&Layout>,
    ) -> Result<Plan, RenderError> {
        let support = scene.fluid.kernel_radius;
        let voxel = settings.voxel as f32;
        let march = intersect(&fluid.grown(support + voxel as f64), &in_view(scene));
        let has_fluid = (0..3).all(|a| fluid.min[a] <= fluid.max[a] && march.min[a] <= march.max[a]);
        // The volume reaches past the subdomain by what a sample taken here can reach: a march step
        // back (the crossing interval), a voxel for the gradient, a voxel for the trilinear cell.
        let dt = 0.5 * voxel;
        let margin = dt as f64 + 4.0 * voxel as f64;
        let subdomain = |rank: usize| layout.map_or(Region::ALL, |l| l.subdomain(rank));
        let regions: Vec<Region> = (0..comm.size())
            .map(|rank| {
                let mut r = intersect(&subdomain(rank).grown(margin), &march);
                for a in 0..3 {
                    if !has_fluid || r.min[a] > r.max[a] {
                        (r.min[a], r.max[a]) = (0.0, 0.0);
                    }
                }
                r
            })
            .collect();
        let lattice = volume::lattice(&regions[comm.rank()], voxel);
        let nodes: u64 = lattice.1.iter().map(|&d| d as u64).product();
        let mut too_large = [if nodes > volume::MAX_NODES { 1.0 } else { 0.0 }];
        comm.sum(&mut too_large);
        if too_large[0] > 0.0 {
            return Err(if nodes > volume::MAX_NODES {
                RenderError::VolumeTooLarge { nodes, voxel: voxel as f64 }
            } else {
                RenderError::OtherRank
            });
        }
        let to32 = |v: [f64; 3]| v.map(|c| c as f32);
        Ok(Plan {
            regions,
            lattice,
            voxel,
            dt,
            // Every node of a volume sums the particles within the support of it; the lattice
            // reaches a voxel past the region.
            reach: support + voxel as f64,
            march_box: has_fluid.then(|| (to32(march.min), to32(march.max))),
            env: Environment::of_scene(scene),
            camera: Camera::of_scene(scene, settings),
        })
    }

    fn optics(&self, scene: &Scene, settings: &Render) -> Optics<'_> {
        Optics {
            env: &self.env,
            march_box: self.march_box,
            threshold: settings.threshold as f32,
            dt: self.dt,
            refractive_index: settings.refractive_index as f32,
            colour: settings.colour.map(|c| c as f32),
            absorption_length: ABSORPTION_RADII * scene.fluid.kernel_radius as f32,
        }
    }

    /// The image on `gpu` (one rank) of `particles`.
    fn on_gpu(
        &self,
        scene: &Scene,
        settings: &Render,
        particles: GpuParticles,
        gpu: &mut GpuRenderer,
    ) -> Result<Rendered, RenderError> {
        let count = particles.len();
        let optics = self.optics(scene, settings);
        let (mode, depth, camera) = (settings.mode, settings.depth, &self.camera);
        let (rgb, times) = gpu.render(scene, mode, depth, particles, self.lattice, self.voxel, &optics, camera)?;
        let stats = Stats {
            rounds: 1,
            particles: count as u64,
            volume_seconds: times.volume,
            trace_seconds: times.trace,
            gpu: true,
            ..Stats::default()
        };
        Ok(Rendered { image: Some(Image { width: camera.width(), height: camera.height(), rgb }), stats })
    }
}

/// Renders the fluid particles at `positions` (this rank's; all of them on one rank) with the
/// scene's geometry and `settings`, on the ranks of `comm` split by `layout` (`None` on one
/// rank), on `gpu` when given and on one rank (several ranks render on the CPU). A collective:
/// every rank calls it; rank 0 gets the image.
pub fn render(
    scene: &Scene,
    settings: &Render,
    positions: &[V3],
    comm: &dyn Communicator,
    layout: Option<&Layout>,
    gpu: Option<&mut GpuRenderer>,
) -> Result<Rendered, RenderError> {
    // The fluid's box over every rank.
    let mut mine =
        [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for p in positions.iter().filter(|p| p.iter().all(|c| c.is_finite())) {
        for a in 0..3 {
            mine[a] = mine[a].min(p[a] as f64);
            mine[3 + a] = mine[3 + a].max(p[a] as f64);
        }
    }
    let all = comm.all_gather(&mine);
    let fluid = Region {
        min: std::array::from_fn(|a| all.iter().skip(a).step_by(6).copied().fold(f64::INFINITY, f64::min)),
        max: std::array::from_fn(|a| all.iter().skip(3 + a).step_by(6).copied().fold(f64::NEG_INFINITY, f64::max)),
    };
    let plan = Plan::new(scene, settings, fluid, comm, layout)?;
    let held = halo(positions, comm, |rank| plan.regions[rank].grown(plan.reach));
    if let Some(gpu) = gpu.filter(|_| comm.size() == 1) {
        return plan.on_gpu(scene, settings, GpuParticles::Host(&held), gpu);
    }
    let started = Instant::now();
    let (mass, h, voxel) = (scene.fluid.mass as f32, scene.fluid.kernel_radius as f32, plan.voxel);
    let me = comm.rank();
    let mine = &plan.regions[me];
    let volume = match scene.kernel {
        KernelKind::Muller2003 => Volume::build(&held, mass, Muller2003::new(h), voxel, mine),
        KernelKind::CubicSpline => Volume::build(&held, mass, CubicSpline::new(h), voxel, mine),
        KernelKind::WendlandC2 => Volume::build(&held, mass, WendlandC2::new(h), voxel, mine),
    }?;
    let volume_seconds = started.elapsed().as_secs_f64();
    let tracer = Tracer { volume: &volume, partition: Partition { layout, me }, optics: plan.optics(scene, settings) };
    let camera = &plan.camera;
    let (pixels, mut stats) = match settings.mode {
        RenderMode::Raytrace => raytrace(&tracer, camera, settings.depth, comm),
        RenderMode::Diffuse => diffuse(&tracer, camera, comm),
    };
    let image = pixels.map(|p| Image::from_linear(camera.width(), camera.height(), &p));
    stats.particles = held.len() as u64;
    stats.volume_seconds = volume_seconds;
    stats.trace_seconds = started.elapsed().as_secs_f64() - volume_seconds;
    Ok(Rendered { image, stats })
}

/// Renders a one-rank run's fluid on `gpu` from the solver's own device buffer (`device`: no
/// copy to the host and back; the box from its extent): the same image as `render` of those
/// positions.
pub fn render_resident(
    scene: &Scene,
    settings: &Render,
    device: &DevicePositions,
    gpu: &mut GpuRenderer,
) -> Result<Rendered, RenderError> {
    let fluid = Region { min: device.extent.map(|e| e.0), max: device.extent.map(|e| e.1) };
    let plan = Plan::new(scene, settings, fluid, &Single, None)?;
    plan.on_gpu(scene, settings, GpuParticles::Device(&device.positions), gpu)
}

/// This rank's particles in `reach(me)` and every other rank's in it: each rank sends each other
/// rank its particles in that rank's reach (one message round with every rank).
fn halo(positions: &[V3], comm: &dyn Communicator, reach: impl Fn(usize) -> Region) -> Vec<V3> {
    let me = comm.rank();
    let mine = reach(me);
    let mut held: Vec<V3> = positions.iter().filter(|p| holds(&mine, p)).copied().collect();
    if comm.size() == 1 {
        return held;
    }
    let partners: Vec<usize> = (0..comm.size()).filter(|&r| r != me).collect();
    let outgoing: Vec<Vec<V3>> = partners
        .iter()
        .map(|&r| {
            let theirs = reach(r);
            positions.iter().filter(|p| holds(&theirs, p)).copied().collect()
        })
        .collect();
    held.extend(exchange(comm, &partners, &outgoing).into_iter().flatten());
    held
}

/// Sends `outgoing[k]` to `partners[k]` and returns what each sent (a symmetric relation).
fn exchange<T: Pod>(comm: &dyn Communicator, partners: &[usize], outgoing: &[Vec<T>]) -> Vec<Vec<T>> {
    let sizes: Vec<u64> = outgoing.iter().map(|o| (o.len() * size_of::<T>()) as u64).collect();
    let incoming_sizes = comm.exchange_counts(partners, &sizes);
    let mut incoming: Vec<Vec<u8>> = incoming_sizes.iter().map(|&n| vec![0u8; n as usize]).collect();
    let out: Vec<&[u8]> = outgoing.iter().map(|o| bytemuck::cast_slice(o.as_slice())).collect();
    let mut into: Vec<&mut [u8]> = incoming.iter_mut().map(|v| v.as_mut_slice()).collect();
    comm.exchange_into(partners, &out, &mut into);
    incoming.iter().map(|bytes| bytemuck::pod_collect_to_vec(bytes)).collect()
}

/// One pixel's light from one rank.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct PixelSum {
    pixel: u64,
    rgb: [f64; 3],
}

/// Ray tracing with hand-over: each rank starts the primary rays whose first interval it owns,
/// follows rays until they end or leave, and hands the leavers to their owners, round after
/// round until no ray is left anywhere; then rank 0 sums every rank's light per pixel.
fn raytrace(tracer: &Tracer, camera: &Camera, depth: u32, comm: &dyn Communicator) -> (Option<Vec<[f64; 3]>>, Stats) {
    let me = comm.rank();
    let n = camera.width() * camera.height();
    let mut queue: Vec<Ray> = (0..n)
        .into_par_iter()
        .filter_map(|pixel| {
            let ray = tracer.spawn(camera.eye, camera.direction(pixel), [1.0; 3], pixel, depth, false);
            (tracer.first_owner(&ray) == me).then_some(ray)
        })
        .collect();
    let mut light = vec![[0.0f64; 3]; n as usize];
    let mut stats = Stats::default();
    let partners: Vec<usize> = (0..comm.size()).filter(|&r| r != me).collect();
    loop {
        stats.rounds += 1;
        let traced: Vec<Traced> = queue
            .par_chunks(RAYS_PER_TASK)
            .map(|rays| {
                let mut out = Traced::default();
                rays.iter().for_each(|&r| tracer.follow(r, &mut out));
                out
            })
            .collect();
        let mut outgoing: Vec<Vec<Ray>> = vec![Vec::new(); partners.len()];
        for t in traced {
            stats.segments += t.segments;
            for (pixel, rgb) in t.light {
                let sum = &mut light[pixel as usize];
                (0..3).for_each(|c| sum[c] += rgb[c] as f64);
            }
            for (rank, ray) in t.forward {
                let slot = if rank < me { rank } else { rank - 1 };
                outgoing[slot].push(ray);
            }
        }
        let sent: usize = outgoing.iter().map(Vec::len).sum();
        stats.forwarded += sent as u64;
        let mut pending = [sent as f64];
        comm.sum(&mut pending);
        if pending[0] == 0.0 {
            break;
        }
        queue = exchange(comm, &partners, &outgoing).into_iter().flatten().collect();
    }
    let sums: Vec<PixelSum> = light
        .iter()
        .enumerate()
        .filter(|(_, rgb)| rgb.iter().any(|&c| c != 0.0))
        .map(|(pixel, &rgb)| PixelSum { pixel: pixel as u64, rgb })
        .collect();
    let gathered = comm.gather_bytes(bytemuck::cast_slice(sums.as_slice()));
    let image = gathered.map(|ranks| {
        let mut image = vec![[0.0f64; 3]; n as usize];
        for bytes in ranks {
            for s in bytemuck::pod_collect_to_vec::<u8, PixelSum>(&bytes) {
                let sum = &mut image[s.pixel as usize];
                (0..3).for_each(|c| sum[c] += s.rgb[c]);
            }
        }
        image
    });
    (image, stats)
}

/// One rank's first hit on a primary ray.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct Hit {
    pixel: u32,
    depth: f32,
    rgb: V3,
}

/// Diffuse rendering with sort-last depth compositing: every rank marches its part of each
/// primary ray and sends its first hit (depth and colour); rank 0 keeps the nearest hit per
/// pixel and shows the environment where there is none.
fn diffuse(tracer: &Tracer, camera: &Camera, comm: &dyn Communicator) -> (Option<Vec<[f64; 3]>>, Stats) {
    let n = camera.width() * camera.height();
    let marched: Vec<Option<Hit>> = (0..n)
        .into_par_iter()
        .filter_map(|pixel| {
            let mut ray = tracer.spawn(camera.eye, camera.direction(pixel), [1.0; 3], pixel, 0, false);
            if !tracer.enter(&mut ray) {
                return None;
            }
            Some(match tracer.march(&mut ray) {
                March::Hit(t) => {
                    let normal = tracer.normal(vec3::along(ray.origin, ray.dir, t), ray.dir);
                    Some(Hit { pixel, depth: t, rgb: tracer.diffuse(normal, ray.dir) })
                }
                March::Leave(_) | March::End => None,
            })
        })
        .collect();
    let stats = Stats { segments: marched.len() as u64, rounds: 1, ..Stats::default() };
    let hits: Vec<Hit> = marched.into_iter().flatten().collect();
    let gathered = comm.gather_bytes(bytemuck::cast_slice(hits.as_slice()));
    let image = gathered.map(|ranks| {
        let mut nearest: Vec<Option<Hit>> = vec![None; n as usize];
        for bytes in ranks {
            for hit in bytemuck::pod_collect_to_vec::<u8, Hit>(&bytes) {
                let slot = &mut nearest[hit.pixel as usize];
                if slot.is_none_or(|h| hit.depth < h.depth) {
                    *slot = Some(hit);
                }
            }
        }
        nearest
            .par_iter()
            .enumerate()
            .map(|(pixel, hit)| {
                let rgb =
                    hit.map_or_else(|| tracer.optics.env.shade(camera.eye, camera.direction(pixel as u32)), |h| h.rgb);
                rgb.map(|c| c as f64)
            })
            .collect()
    });
    (image, stats)
}

/// The path of rendered image `index`: `dir/render_NNNNN.png`.
pub fn image_path(dir: &Path, index: usize) -> PathBuf {
    dir.join(format!("render_{index:05}.png"))
}

/// What one image of a run cost \[s\]: the copy of the positions to the host, the volume, the rays (`Stats`),
/// and writing the PNG (rank 0).
#[derive(Debug, Clone, Copy, Default)]
struct ImageTimes {
    snapshot: f64,
    volume: f64,
    trace: f64,
    write: f64,
}

/// The medians over a run's images of what each cost (`summary.json` `render`) \[s\].
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RenderSummary {
    pub images: u64,
    /// "cuda" or "cpu".
    pub renderer: String,
    /// Finding the positions (`snapshot_seconds`), volume, rays and PNG together.
    pub seconds: f64,
    /// Finding the positions: their copy to the host, or, for a one-rank GPU run rendered from
    /// the solver's buffer, the reduction of their extent.
    pub snapshot_seconds: f64,
    pub volume_seconds: f64,
    pub trace_seconds: f64,
    pub write_seconds: f64,
    pub width: u32,
    pub height: u32,
}

/// The images of a run: `render_NNNNN.png` every `output render-interval` of simulated time,
/// written by rank 0. Exists only when the scene has a `render` node. A run on one GPU renders
/// on it (`gpu`), any other on the CPU.
pub struct Recorder {
    settings: Render,
    interval: f64,
    next: f64,
    dir: PathBuf,
    written: usize,
    gpu: Option<GpuRenderer>,
    times: Vec<ImageTimes>,
}

impl Recorder {
    /// The recorder of the scene's `render` node (`None` without one, or without an interval).
    pub fn new(scene: &Scene, dir: &Path) -> Option<Recorder> {
        let settings = scene.render.clone()?;
        let interval = scene.output.render_interval?;
        Some(Recorder {
            settings,
            interval,
            next: 0.0,
            dir: dir.to_path_buf(),
            written: 0,
            gpu: None,
            times: Vec::new(),
        })
    }

    /// Renders the backend's state when simulated time `t` has reached the next image time.
    /// A collective over the ranks of `comm`.
    pub fn at(
        &mut self,
        scene: &Scene,
        t: f64,
        backend: &mut dyn Backend,
        comm: &dyn Communicator,
    ) -> Result<(), RenderError> {
        if t < self.next {
            return Ok(());
        }
        self.next = ((t / self.interval).floor() + 1.0) * self.interval;
        let started = Instant::now();
        // One rank on a GPU: rendered there from the solver's buffer.
        let resident = if comm.size() == 1 { backend.device_positions() } else { None };
        let (rendered, snapshot_seconds) = match resident {
            Some(device) => {
                let device = device?;
                let gpu = match &mut self.gpu {
                    Some(gpu) => gpu,
                    None => self.gpu.insert(GpuRenderer::on_stream(scene, device.stream.clone())?),
                };
                let located = started.elapsed().as_secs_f64();
                (render_resident(scene, &self.settings, &device, gpu)?, located)
            }
            None => {
                if self.gpu.is_none() && backend.name() == "cuda" && comm.size() == 1 {
                    self.gpu = Some(GpuRenderer::new(scene, 0)?);
                }
                let positions = backend.positions();
                let copied = started.elapsed().as_secs_f64();
                (render(scene, &self.settings, &positions, comm, backend.layout(), self.gpu.as_mut())?, copied)
            }
        };
        let writing = Instant::now();
        let written = match &rendered.image {
            Some(image) => image.write_png(&image_path(&self.dir, self.written), FRAME_COMPRESSION),
            None => Ok(()),
        };
        let every_rank = comm.all_ok(written.is_ok());
        written?;
        if !every_rank {
            return Err(RenderError::Io {
                path: image_path(&self.dir, self.written),
                source: std::io::Error::other("rank 0 could not write the image"),
            });
        }
        self.times.push(ImageTimes {
            snapshot: snapshot_seconds,
            volume: rendered.stats.volume_seconds,
            trace: rendered.stats.trace_seconds,
            write: writing.elapsed().as_secs_f64(),
        });
        self.written += 1;
        Ok(())
    }

    /// The medians of what this run's images cost (`None` before the first).
    pub fn summary(&self) -> Option<RenderSummary> {
        if self.times.is_empty() {
            return None;
        }
        let median = |f: fn(&ImageTimes) -> f64| crate::backend::median(self.times.iter().map(f).collect());
        let [width, height] = self.settings.size;
        Some(RenderSummary {
            images: self.times.len() as u64,
            renderer: if self.gpu.is_some() { "cuda" } else { "cpu" }.to_string(),
            seconds: median(|t| t.snapshot + t.volume + t.trace + t.write),
            snapshot_seconds: median(|t| t.snapshot),
            volume_seconds: median(|t| t.volume),
            trace_seconds: median(|t| t.trace),
            write_seconds: median(|t| t.write),
            width,
            height,
        })
    }

    /// Images written so far.
    pub fn written(&self) -> usize {
        self.written
    }

    /// When the next image is due \[s\] and the images written so far (for a checkpoint).
    pub fn position(&self) -> (f64, usize) {
        (self.next, self.written)
    }

    /// Goes on from a checkpoint's `position`.
    pub fn resume_at(&mut self, (next, written): (f64, usize)) {
        (self.next, self.written) = (next, written);
    }
}
