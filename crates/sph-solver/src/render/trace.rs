//! Rays through the density volume: marching at fixed steps with empty-space skipping, the
//! crossing refined by bisection, and what a ray does at the surface: in `raytrace` mode it
//! splits into a reflected and a refracted ray weighted by Fresnel's reflectance in Schlick's
//! approximation (Schlick 1994), to a fixed number of generations; in `diffuse` mode it is
//! shaded by the normal.
//!
//! The tracing is iterative (a stack of pending rays, no recursion: the seed report's lesson for
//! CUDA), and every ray carries its whole state (`Ray`), so a ray that leaves a rank's subdomain
//! is handed to the owner as it is — the distributed ray tracing the seed left as future work.
//! A ray samples the density at t_k = t_start + k dt; the interval (t_k, t_k+1) belongs to the
//! owner of the point at t_k+1, which decides whether the ray crosses the surface there, so the
//! first crossing, and everything after it, is the single-rank one bit for bit.

use bytemuck::{Pod, Zeroable};

use super::environment::{Environment, OFFSET_VOXELS};
use super::vec3::{self, V3};
use super::volume::Volume;
use crate::backend::halo::Layout;

/// Bisection steps on a crossing interval: the surface to 1/1024 of a march step.
const BISECTIONS: u32 = 10;
/// A secondary ray whose weight is below this on every channel is not traced.
const MIN_WEIGHT: f32 = 1.0 / 512.0;

/// A ray and everything needed to continue it on any rank (60 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct Ray {
    pub origin: V3,
    /// Unit direction.
    pub dir: V3,
    /// What the ray's light contributes to its pixel, per channel.
    pub weight: V3,
    /// Where the march starts and ends (the fluid's box or the first surface, whichever is
    /// nearer) \[m\].
    pub t_start: f32,
    pub t_limit: f32,
    /// The march step reached: the last sample taken is at t_start + k dt.
    pub k: u32,
    pub pixel: u32,
    /// Generations of secondary rays still allowed.
    pub remaining: u32,
    /// 1 when travelling inside the fluid (looking for the way out).
    pub inside: u32,
}

/// Where a march ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum March {
    /// The surface, at this t.
    Hit(f32),
    /// The next interval belongs to this rank.
    Leave(usize),
    /// No surface before `t_limit`.
    End,
}

/// Who owns which part of space: one rank, or the subdomains of a layout.
#[derive(Debug, Clone, Copy)]
pub struct Partition<'a> {
    pub layout: Option<&'a Layout>,
    pub me: usize,
}

impl Partition<'_> {
    #[inline]
    pub fn owner(&self, p: V3) -> usize {
        self.layout.map_or(0, |l| l.owner(p))
    }

    /// This rank's subdomain as f32 bounds (infinite at the outer ends).
    pub fn region(&self) -> (V3, V3) {
        match self.layout {
            Some(l) => {
                let r = l.subdomain(self.me);
                (r.min.map(|c| c as f32), r.max.map(|c| c as f32))
            }
            None => ([f32::NEG_INFINITY; 3], [f32::INFINITY; 3]),
        }
    }
}

/// The contributions and hand-overs of some rays.
#[derive(Debug, Default)]
pub struct Traced {
    /// (pixel, light) in the order found.
    pub light: Vec<(u32, V3)>,
    /// Rays to continue on another rank.
    pub forward: Vec<(usize, Ray)>,
    /// Ray segments followed.
    pub segments: u64,
    stack: Vec<Ray>,
}

/// What a ray meets besides the density, and how it marches: the same on every rank and on
/// both renderers (the GPU's `render::gpu` takes it as it is).
pub struct Optics<'a> {
    pub env: &'a Environment,
    /// The box rays march in (`None` without fluid).
    pub march_box: Option<(V3, V3)>,
    pub threshold: f32,
    /// March step \[m\].
    pub dt: f32,
    pub refractive_index: f32,
    pub colour: V3,
    /// Distance in the fluid over which white light becomes `colour` \[m\].
    pub absorption_length: f32,
}

/// Everything a ray meets, on one rank.
pub struct Tracer<'a> {
    pub volume: &'a Volume,
    pub partition: Partition<'a>,
    pub optics: Optics<'a>,
}

impl Tracer<'_> {
    /// A ray from `origin` along the unit `dir`, its march range set from the fluid's box and
    /// the environment.
    pub fn spawn(&self, origin: V3, dir: V3, weight: V3, pixel: u32, remaining: u32, inside: bool) -> Ray {
        let (mut t_start, mut t_limit) = (0.0, 0.0);
        if let Some((near, far, _, _)) = self.optics.march_box.and_then(|(lo, hi)| vec3::slab(origin, dir, lo, hi)) {
            let surface = self.optics.env.hit(origin, dir).map_or(f32::INFINITY, |s| s.t);
            t_start = near.max(0.0);
            t_limit = far.min(surface).max(t_start);
        }
        Ray { origin, dir, weight, t_start, t_limit, k: 0, pixel, remaining, inside: inside as u32 }
    }

    #[inline]
    fn t(&self, ray: &Ray, k: u32) -> f32 {
        (ray.t_start + k as f32 * self.optics.dt).min(ray.t_limit)
    }

    #[inline]
    fn crossed(&self, ray: &Ray, density: f32) -> bool {
        if ray.inside != 0 {
            density < self.optics.threshold
        } else {
            density >= self.optics.threshold
        }
    }

    /// The rank that continues `ray` first.
    pub fn first_owner(&self, ray: &Ray) -> usize {
        if ray.t_start >= ray.t_limit {
            return 0;
        }
        self.partition.owner(vec3::along(ray.origin, ray.dir, self.t(ray, ray.k + 1)))
    }

    /// Marches `ray` from its step `k` to the surface, to the end of its range, or to the first
    /// interval another rank owns.
    pub fn march(&self, ray: &mut Ray) -> March {
        loop {
            let t_k = self.t(ray, ray.k);
            if t_k >= ray.t_limit {
                return March::End;
            }
            let t_next = self.t(ray, ray.k + 1);
            let next = vec3::along(ray.origin, ray.dir, t_next);
            let owner = self.partition.owner(next);
            if owner != self.partition.me {
                return March::Leave(owner);
            }
            if let Some(k) = self.skip(ray, t_k) {
                ray.k = k;
                continue;
            }
            if self.crossed(ray, self.volume.sample(next)) {
                let (mut lo, mut hi) = (t_k, t_next);
                for _ in 0..BISECTIONS {
                    let mid = 0.5 * (lo + hi);
                    if self.crossed(ray, self.volume.sample(vec3::along(ray.origin, ray.dir, mid))) {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                return March::Hit(0.5 * (lo + hi));
            }
            ray.k += 1;
        }
    }

    /// Empty-space skipping: when the brick at the sample t_k holds no crossing for this ray
    /// (all below the threshold outside the fluid, all above inside), the last step still in
    /// that brick.
    fn skip(&self, ray: &Ray, t_k: f32) -> Option<u32> {
        let (brick, lo, hi) = self.volume.brick(vec3::along(ray.origin, ray.dir, t_k))?;
        let empty = if ray.inside != 0 { lo >= self.optics.threshold } else { hi < self.optics.threshold };
        if !empty {
            return None;
        }
        let (min, max) = self.volume.brick_box(brick);
        let (_, exit, _, _) = vec3::slab(ray.origin, ray.dir, min, max)?;
        let mut k = ((exit.min(ray.t_limit) - ray.t_start) / self.optics.dt).floor().max(0.0) as u32;
        while k > ray.k {
            let p = vec3::along(ray.origin, ray.dir, self.t(ray, k));
            if self.volume.brick(p).is_some_and(|b| b.0 == brick) {
                return Some(k);
            }
            k -= 1;
        }
        None
    }

    /// If this rank owns part of the primary `ray`'s march, moves it to the first interval it
    /// owns (sort-last rendering: each rank marches its own part of every primary ray).
    pub fn enter(&self, ray: &mut Ray) -> bool {
        if self.partition.layout.is_none() {
            return true;
        }
        let (min, max) = self.partition.region();
        let pad = self.optics.dt;
        let grown = (min.map(|c| c - pad), max.map(|c| c + pad));
        let Some((near, far, _, _)) = vec3::slab(ray.origin, ray.dir, grown.0, grown.1) else { return false };
        ray.k = (((near - ray.t_start) / self.optics.dt).floor() - 1.0).max(0.0) as u32;
        loop {
            let t_k = self.t(ray, ray.k);
            if t_k >= ray.t_limit || t_k > far {
                return false;
            }
            let next = vec3::along(ray.origin, ray.dir, self.t(ray, ray.k + 1));
            if self.partition.owner(next) == self.partition.me {
                return true;
            }
            ray.k += 1;
        }
    }

    /// The outward unit normal of the surface at `p` (density decreases outwards); facing the
    /// ray when the density has no gradient there.
    pub fn normal(&self, p: V3, dir: V3) -> V3 {
        let g = self.volume.gradient(p);
        if vec3::dot(g, g) > 0.0 {
            vec3::normalize(vec3::scale(g, -1.0))
        } else {
            vec3::scale(dir, -1.0)
        }
    }

    /// The diffuse colour of the fluid's surface with outward normal `normal` seen along `dir`.
    pub fn diffuse(&self, normal: V3, dir: V3) -> V3 {
        let facing = if vec3::dot(normal, dir) > 0.0 { vec3::scale(normal, -1.0) } else { normal };
        vec3::scale(self.optics.colour, self.optics.env.lambert(facing))
    }

    /// The weight of `ray` after travelling to `t` (absorbed inside the fluid, Beer-Lambert).
    fn absorbed(&self, ray: &Ray, t: f32) -> V3 {
        if ray.inside == 0 {
            return ray.weight;
        }
        let d = t / self.optics.absorption_length;
        std::array::from_fn(|c| ray.weight[c] * self.optics.colour[c].max(1e-3).powf(d))
    }

    /// Follows `ray` and the rays it spawns on this rank: their light into `out.light`, the
    /// rays that leave into `out.forward`.
    pub fn follow(&self, ray: Ray, out: &mut Traced) {
        out.stack.push(ray);
        while let Some(mut ray) = out.stack.pop() {
            out.segments += 1;
            match self.march(&mut ray) {
                March::Leave(rank) => out.forward.push((rank, ray)),
                March::End => {
                    let light = vec3::mul(self.absorbed(&ray, ray.t_limit), self.optics.env.shade(ray.origin, ray.dir));
                    out.light.push((ray.pixel, light));
                }
                March::Hit(t) => {
                    let p = vec3::along(ray.origin, ray.dir, t);
                    let normal = self.normal(p, ray.dir);
                    let weight = self.absorbed(&ray, t);
                    if ray.remaining == 0 {
                        out.light.push((ray.pixel, vec3::mul(weight, self.diffuse(normal, ray.dir))));
                        continue;
                    }
                    self.split(&ray, p, normal, weight, &mut out.stack);
                }
            }
        }
    }

    /// The reflected and refracted rays at a surface point `p` with outward `normal`, weighted
    /// by Schlick's (1994) reflectance R = R0 + (1 - R0) (1 - cos)^5, cos on the side of the
    /// lower index; total internal reflection reflects everything.
    fn split(&self, ray: &Ray, p: V3, normal: V3, weight: V3, stack: &mut Vec<Ray>) {
        let inside = ray.inside != 0;
        let n = self.optics.refractive_index;
        // The normal on the ray's side, and n1 / n2.
        let (facing, eta) = if inside { (vec3::scale(normal, -1.0), n) } else { (normal, 1.0 / n) };
        let cos_i = (-vec3::dot(ray.dir, facing)).clamp(0.0, 1.0);
        let reflected = vec3::normalize(vec3::along(ray.dir, facing, 2.0 * cos_i));
        let k = 1.0 - eta * eta * (1.0 - cos_i * cos_i);
        let r0 = ((n - 1.0) / (n + 1.0)).powi(2);
        let (reflectance, refracted) = if k < 0.0 {
            (1.0, None)
        } else {
            let cos_t = k.sqrt();
            let cos = if inside { cos_t } else { cos_i };
            let r = r0 + (1.0 - r0) * (1.0 - cos).powi(5);
            (r, Some(vec3::normalize(vec3::along(vec3::scale(ray.dir, eta), facing, eta * cos_i - cos_t))))
        };
        let offset = OFFSET_VOXELS * self.volume.voxel();
        let mut push = |dir: V3, share: f32, into: bool| {
            let w = vec3::scale(weight, share);
            if w.iter().any(|&c| c >= MIN_WEIGHT) {
                let side = if into == inside { facing } else { vec3::scale(facing, -1.0) };
                let origin = vec3::along(p, side, offset);
                stack.push(self.spawn(origin, dir, w, ray.pixel, ray.remaining - 1, into));
            }
        };
        push(reflected, reflectance, inside);
        if let Some(dir) = refracted {
            push(dir, 1.0 - reflectance, !inside);
        }
    }
}
