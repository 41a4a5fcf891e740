//! The few 3-vector operations of the renderer, on `[f32; 3]` (the particles' precision; the
//! CUDA twins are float3 operations).

pub type V3 = [f32; 3];

#[inline(always)]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline(always)]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline(always)]
pub fn scale(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// a + b s
#[inline(always)]
pub fn along(a: V3, b: V3, s: f32) -> V3 {
    [a[0] + b[0] * s, a[1] + b[1] * s, a[2] + b[2] * s]
}

/// Component-wise product.
#[inline(always)]
pub fn mul(a: V3, b: V3) -> V3 {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2]]
}

#[inline(always)]
pub fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
pub fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// The unit vector along `a` (zero for zero).
#[inline(always)]
pub fn normalize(a: V3) -> V3 {
    let n = dot(a, a).sqrt();
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        a
    }
}

/// a (1 - s) + b s
#[inline(always)]
pub fn mix(a: V3, b: V3, s: f32) -> V3 {
    along(scale(a, 1.0 - s), b, s)
}

/// The parameter interval [t_near, t_far] of the ray `origin + t dir` inside the box
/// [min, max] (slab method, Kay & Kajiya 1986), with the axis and side (0 = min, 1 = max) of
/// the face where it leaves; `None` when it misses. Infinite box sides are fine.
#[inline]
pub fn slab(origin: V3, dir: V3, min: V3, max: V3) -> Option<(f32, f32, usize, usize)> {
    let (mut near, mut far, mut exit) = (f32::NEG_INFINITY, f32::INFINITY, (0, 0));
    for a in 0..3 {
        if dir[a] == 0.0 {
            if origin[a] < min[a] || origin[a] > max[a] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / dir[a];
        let (t0, t1) = ((min[a] - origin[a]) * inv, (max[a] - origin[a]) * inv);
        let (lo, hi, side) = if t0 <= t1 { (t0, t1, 1) } else { (t1, t0, 0) };
        near = near.max(lo);
        if hi < far {
            far = hi;
            exit = (a, side);
        }
    }
    (near <= far).then_some((near, far, exit.0, exit.1))
}
