//! The pinhole camera: the scene's `render.camera`, with what it leaves out placed from the
//! scene's bounds, and the primary ray through each pixel.

use super::vec3::{self, V3};
use crate::scene::{Render, Scene};

/// A resolved camera.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    pub eye: V3,
    /// Unit vectors: view direction, image right and image up.
    forward: V3,
    right: V3,
    up: V3,
    /// tan(fov / 2).
    tan_half: f32,
    width: u32,
    height: u32,
}

/// The up axis (opposite gravity; z without gravity) and its sign.
pub fn up_axis(scene: &Scene) -> (usize, f32) {
    let (axis, sign) = crate::scene::geometry::up(scene.effects.gravity);
    (axis, sign as f32)
}

/// The box the default camera frames: the tank, else the fluid blocks.
pub(crate) fn framed_box(scene: &Scene) -> ([f64; 3], [f64; 3]) {
    match &scene.boundary.tank {
        Some(t) => (t.min, t.max),
        None => scene.blocks.iter().fold(([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]), |(lo, hi), b| {
            (std::array::from_fn(|a| lo[a].min(b.min[a])), std::array::from_fn(|a| hi[a].max(b.max[a])))
        }),
    }
}

impl Camera {
    /// The scene's camera for `render`: given parts as given; the target defaults to the centre
    /// of the tank (else of the blocks), the up direction to the up axis, and the eye to a point
    /// in front of the box (on the side of its second horizontal axis), above it, far enough for
    /// the bounding sphere of the box to fit the narrower field of view.
    pub fn of_scene(scene: &Scene, render: &Render) -> Camera {
        let (up_index, up_sign) = up_axis(scene);
        let (lo, hi) = framed_box(scene);
        let centre: [f64; 3] = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
        let radius = 0.5 * (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
        let mut axis_up = [0.0; 3];
        axis_up[up_index] = up_sign as f64;
        let target = render.camera.target.unwrap_or(centre);
        let [w, h] = render.size;
        let fov = render.camera.fov.to_radians();
        let narrow = fov.min(2.0 * ((fov / 2.0).tan() * w as f64 / h as f64).atan());
        let eye = render.camera.eye.unwrap_or_else(|| {
            let (h1, h2) = ((up_index + 1) % 3, (up_index + 2) % 3);
            let (first, second) = (h1.min(h2), h1.max(h2));
            let mut dir = [0.0; 3];
            dir[first] = 0.25;
            dir[second] = -1.0;
            dir[up_index] = 0.45 * up_sign as f64;
            let n = dir.iter().map(|c| c * c).sum::<f64>().sqrt();
            let distance = 1.05 * radius.max(1e-9) / (narrow / 2.0).sin();
            std::array::from_fn(|a| target[a] + distance * dir[a] / n)
        });
        let to32 = |v: [f64; 3]| v.map(|c| c as f32);
        let forward = vec3::normalize(vec3::sub(to32(target), to32(eye)));
        let mut up = to32(render.camera.up.unwrap_or(axis_up));
        if vec3::dot(vec3::cross(forward, up), vec3::cross(forward, up)) < 1e-12 * vec3::dot(up, up) {
            // Looking along the default up axis: the next axis is up.
            up = [0.0; 3];
            up[(up_index + 1) % 3] = 1.0;
        }
        let right = vec3::normalize(vec3::cross(forward, up));
        let up = vec3::cross(right, forward);
        Camera { eye: to32(eye), forward, right, up, tan_half: (fov / 2.0).tan() as f32, width: w, height: h }
    }

    /// The unit view direction, image right and image up, and tan(fov / 2).
    pub fn basis(&self) -> (V3, V3, V3, f32) {
        (self.forward, self.right, self.up, self.tan_half)
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// The unit direction through the centre of pixel `index` (row-major, top row first).
    pub fn direction(&self, index: u32) -> V3 {
        let (i, j) = (index % self.width, index / self.width);
        let aspect = self.width as f32 / self.height as f32;
        let x = (2.0 * (i as f32 + 0.5) / self.width as f32 - 1.0) * self.tan_half * aspect;
        let y = (1.0 - 2.0 * (j as f32 + 0.5) / self.height as f32) * self.tan_half;
        vec3::normalize(vec3::along(vec3::along(self.forward, self.right, x), self.up, y))
    }
}
