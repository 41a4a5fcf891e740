//! What the fluid sits in: a sky gradient, the tank's closed walls (drawn where a ray leaves the
//! tank, so the walls facing the camera stay see-through), its floor checkered, and the solid
//! boxes, all from the scene's boundary geometry; lit by one directional light.

use super::vec3::{self, V3};
use crate::scene::Scene;

const SKY_HORIZON: V3 = [0.85, 0.89, 0.93];
const SKY_ZENITH: V3 = [0.33, 0.52, 0.80];
const GROUND: V3 = [0.42, 0.41, 0.40];
const WALL: V3 = [0.78, 0.78, 0.76];
const CHECKER: [V3; 2] = [[0.86, 0.86, 0.84], [0.36, 0.37, 0.40]];
const SOLID: V3 = [0.72, 0.45, 0.30];
/// Light that reaches surfaces facing away from the light.
pub const AMBIENT: f32 = 0.3;
/// Distance from a surface at which secondary rays start, in voxels.
pub const OFFSET_VOXELS: f32 = 0.25;

/// The tank as drawn.
#[derive(Debug, Clone)]
struct Tank {
    min: V3,
    max: V3,
    /// Faces (`model::Face` order) with a wall.
    closed: [bool; 6],
    /// The floor face (checkered) and the side of its squares \[m\].
    floor: usize,
    square: f32,
}

/// The scene's surroundings.
#[derive(Debug, Clone)]
pub struct Environment {
    up: usize,
    up_sign: f32,
    /// Unit direction towards the light.
    pub light: V3,
    tank: Option<Tank>,
    solids: Vec<(V3, V3)>,
}

/// A surface hit.
#[derive(Debug, Clone, Copy)]
pub struct Surface {
    pub t: f32,
    /// Unit normal facing the ray.
    pub normal: V3,
    pub colour: V3,
}

/// The tank as the GPU renderer takes it (`render::gpu`): `closed` has bit f for face f.
#[derive(Debug, Clone, Copy)]
pub struct TankFaces {
    pub min: V3,
    pub max: V3,
    pub closed: u32,
    pub floor: usize,
    pub square: f32,
}

impl Environment {
    /// The up axis and its sign.
    pub fn up(&self) -> (usize, f32) {
        (self.up, self.up_sign)
    }

    /// The solid boxes (min, max).
    pub fn solids(&self) -> &[(V3, V3)] {
        &self.solids
    }

    /// The tank's faces, if there is a tank.
    pub fn tank_faces(&self) -> Option<TankFaces> {
        self.tank.as_ref().map(|t| TankFaces {
            min: t.min,
            max: t.max,
            closed: (0..6).filter(|&f| t.closed[f]).map(|f| 1u32 << f).sum(),
            floor: t.floor,
            square: t.square,
        })
    }

    pub fn of_scene(scene: &Scene) -> Environment {
        let (up, up_sign) = super::camera::up_axis(scene);
        let (h1, h2) = ((up + 1) % 3, (up + 2) % 3);
        let mut light = [0.0; 3];
        light[h1] = 0.45;
        light[h2] = -0.6;
        light[up] = up_sign;
        let tank = scene.boundary.tank.as_ref().map(|t| {
            let closed = std::array::from_fn(|f| !t.open[f] && !scene.boundary.periodic[f / 2]);
            let extent = (0..3).filter(|&a| a != up).map(|a| t.max[a] - t.min[a]).fold(0.0, f64::max);
            Tank {
                min: t.min.map(|c| c as f32),
                max: t.max.map(|c| c as f32),
                closed,
                floor: 2 * up + usize::from(up_sign < 0.0),
                square: (extent / 12.0) as f32,
            }
        });
        let solids = scene.boundary.solids.iter().map(|s| (s.min.map(|c| c as f32), s.max.map(|c| c as f32))).collect();
        Environment { up, up_sign, light: vec3::normalize(light), tank, solids }
    }

    /// The nearest surface along `origin + t dir`, t > 0.
    pub fn hit(&self, origin: V3, dir: V3) -> Option<Surface> {
        let mut best: Option<Surface> = None;
        let mut keep = |s: Surface| {
            if s.t > 0.0 && best.is_none_or(|b| s.t < b.t) {
                best = Some(s);
            }
        };
        for (min, max) in &self.solids {
            if let Some((near, _, _, _)) = vec3::slab(origin, dir, *min, *max) {
                let p = vec3::along(origin, dir, near);
                // The entry face: the axis where the point lies on the box surface.
                let axis = (0..3)
                    .min_by(|&a, &b| {
                        let d = |a: usize| (p[a] - min[a]).abs().min((p[a] - max[a]).abs());
                        d(a).total_cmp(&d(b))
                    })
                    .unwrap_or(0);
                let mut normal = [0.0; 3];
                normal[axis] = -dir[axis].signum();
                keep(Surface { t: near, normal, colour: SOLID });
            }
        }
        if let Some(tank) = &self.tank {
            if let Some((_, far, axis, side)) = vec3::slab(origin, dir, tank.min, tank.max) {
                let face = 2 * axis + side;
                if tank.closed[face] {
                    let mut normal = [0.0; 3];
                    normal[axis] = if side == 1 { -1.0 } else { 1.0 };
                    let colour =
                        if face == tank.floor { tank.checker(vec3::along(origin, dir, far), axis) } else { WALL };
                    keep(Surface { t: far, normal, colour });
                }
            }
        }
        best
    }

    /// The colour seen along a ray that meets no fluid: the nearest surface lit by the light,
    /// else the sky (above the horizon) or the ground.
    pub fn shade(&self, origin: V3, dir: V3) -> V3 {
        match self.hit(origin, dir) {
            Some(s) => vec3::scale(s.colour, self.lambert(s.normal)),
            None => self.sky(dir),
        }
    }

    /// Ambient plus diffuse (Lambert) light on a surface with unit `normal`.
    pub fn lambert(&self, normal: V3) -> f32 {
        AMBIENT + (1.0 - AMBIENT) * vec3::dot(normal, self.light).max(0.0)
    }

    fn sky(&self, dir: V3) -> V3 {
        let elevation = dir[self.up] * self.up_sign;
        if elevation < 0.0 {
            GROUND
        } else {
            vec3::mix(SKY_HORIZON, SKY_ZENITH, elevation.sqrt())
        }
    }
}

impl Tank {
    /// The checker colour at `p` on the floor, normal to `axis`.
    fn checker(&self, p: V3, axis: usize) -> V3 {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let cell = |a: usize| ((p[a] - self.min[a]) / self.square).floor() as i64;
        CHECKER[(cell(u) + cell(v)).rem_euclid(2) as usize]
    }
}
