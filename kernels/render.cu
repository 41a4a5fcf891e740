// The renderer on the GPU (seed report section 3.3): the SPH density of the particles on a grid
// (seed eq. 9, `render_scatter`), the least and largest node value of each brick of 8^3 cells
// (`render_bricks`), and one thread per pixel marching its ray to the iso-surface, refined by
// bisection, splitting it there into Fresnel-weighted reflected and refracted rays (Schlick
// 1994) on an explicit stack, no recursion (`render_trace`). Compiled only when a scene renders
// on the GPU, with the scene's smoothing kernel (Slot::Kernel).
//
// Every device function here is the twin of the Rust function of src/render/ named in its
// comment: the same formulas in the same order, so a GPU image equals the CPU image but for the
// density's summation order (atomic adds here, position order there) and powf
// (tests/cuda_parity.rs compares the two by PSNR). One rank: the hand-over of rays between
// ranks is the CPU renderer's.

#include "common.cuh"

// Cells per brick edge. Rust twin: render::volume::BRICK.
#define RENDER_BRICK 8
// Bisection steps on a crossing interval. Rust twin: render::trace::BISECTIONS.
#define RENDER_BISECTIONS 10
// A secondary ray below this weight on every channel is not traced. Rust twin: trace::MIN_WEIGHT.
#define RENDER_MIN_WEIGHT (1.0f / 512.0f)
// Light reaching surfaces facing away from the light. Rust twin: environment::AMBIENT.
#define RENDER_AMBIENT 0.3f
// Distance of a secondary ray's origin from the surface, in voxels. Rust twin: OFFSET_VOXELS.
#define RENDER_OFFSET_VOXELS 0.25f
// The most rays pending on a pixel's stack: one per generation (the schema's largest `depth`,
// 8) and the one being split. Rust twin: render::gpu::MAX_DEPTH + 1.
#define RENDER_STACK 9
// +infinity.
#define RENDER_INF __int_as_float(0x7f800000)
// Render modes. Rust twins: render::gpu::MODE_*.
#define RENDER_RAYTRACE 0u
#define RENDER_DIFFUSE 1u

// Rust twin: render::gpu::RenderParams (layout checked by tests/kernels_compile.rs).
struct RenderParams {
    int first[3];
    unsigned int dims[3];
    unsigned int bricks[3];
    float voxel;
    float inv_voxel;
    unsigned int n;
    float mass;
    float support;
    float support2;
    float eye[3];
    float forward[3];
    float right[3];
    float up[3];
    float tan_half;
    unsigned int width;
    unsigned int height;
    unsigned int has_fluid;
    float march_min[3];
    float march_max[3];
    float threshold;
    float dt;
    float refractive_index;
    float colour[3];
    float absorption_length;
    unsigned int depth;
    unsigned int mode;
    unsigned int up_axis;
    float up_sign;
    float light[3];
    unsigned int has_tank;
    float tank_min[3];
    float tank_max[3];
    unsigned int closed;
    unsigned int floor_face;
    float square;
    unsigned int solids;
};

// Rust twin: render::trace::Ray.
struct Ray {
    float3 origin;
    float3 dir;
    float3 weight;
    float t_start;
    float t_limit;
    unsigned int k;
    unsigned int remaining;
    bool inside;
};

// ---------------------------------------------------------------------------------------------
// 3-vectors. Rust twins: render::vec3.

SPH_DEVICE float3 v3(const float a[3]) { return make_float3(a[0], a[1], a[2]); }
SPH_DEVICE float comp(float3 a, unsigned int i) { return i == 0 ? a.x : (i == 1 ? a.y : a.z); }
SPH_DEVICE void set_comp(float3& a, unsigned int i, float v) {
    if (i == 0) {
        a.x = v;
    } else if (i == 1) {
        a.y = v;
    } else {
        a.z = v;
    }
}
SPH_DEVICE float3 scale3(float3 a, float s) { return make_float3(a.x * s, a.y * s, a.z * s); }
// a + b s. Rust twin: vec3::along.
SPH_DEVICE float3 along3(float3 a, float3 b, float s) { return make_float3(a.x + b.x * s, a.y + b.y * s, a.z + b.z * s); }
SPH_DEVICE float3 mul3(float3 a, float3 b) { return make_float3(a.x * b.x, a.y * b.y, a.z * b.z); }
// Rust twin: vec3::normalize.
SPH_DEVICE float3 normalize3(float3 a) {
    const float n = sqrtf(dot3(a, a));
    return n > 0.0f ? scale3(a, 1.0f / n) : a;
}
// a (1 - s) + b s. Rust twin: vec3::mix.
SPH_DEVICE float3 mix3(float3 a, float3 b, float s) { return along3(scale3(a, 1.0f - s), b, s); }

// The interval of the ray inside the box and the axis and side (0 = min, 1 = max) where it
// leaves; false when it misses. Rust twin: vec3::slab (Kay & Kajiya 1986).
SPH_DEVICE bool slab(float3 o, float3 d, float3 lo3, float3 hi3, float& near, float& far, unsigned int& axis,
                     unsigned int& side) {
    near = -RENDER_INF;
    far = RENDER_INF;
    axis = 0;
    side = 0;
    for (unsigned int a = 0; a < 3; ++a) {
        const float oa = comp(o, a), da = comp(d, a), mn = comp(lo3, a), mx = comp(hi3, a);
        if (da == 0.0f) {
            if (oa < mn || oa > mx) {
                return false;
            }
            continue;
        }
        const float inv = 1.0f / da;
        const float t0 = (mn - oa) * inv, t1 = (mx - oa) * inv;
        const bool forward = t0 <= t1;
        const float lo = forward ? t0 : t1, hi = forward ? t1 : t0;
        near = fmaxf(near, lo);
        if (hi < far) {
            far = hi;
            axis = a;
            side = forward ? 1u : 0u;
        }
    }
    return near <= far;
}

// ---------------------------------------------------------------------------------------------
// The density volume. Rust twin: render::volume::Volume.

// The node value at local index i (0 outside). Rust twin: Volume::node.
SPH_DEVICE float volume_node(const RenderParams& p, const float* values, long long i0, long long i1, long long i2) {
    if (i0 < 0 || i1 < 0 || i2 < 0 || i0 >= p.dims[0] || i1 >= p.dims[1] || i2 >= p.dims[2]) {
        return 0.0f;
    }
    return values[((size_t)i2 * p.dims[1] + (size_t)i1) * p.dims[0] + (size_t)i0];
}

// The cell of x (local index of its lower node) and the position in it. Rust twin: Volume::cell.
SPH_DEVICE void volume_cell(const RenderParams& p, float3 x, long long c[3], float f[3]) {
    for (unsigned int a = 0; a < 3; ++a) {
        const float u = comp(x, a) * p.inv_voxel;
        const float g = floorf(u);
        c[a] = (long long)g - p.first[a];
        f[a] = u - g;
    }
}

SPH_DEVICE float lerp1(float a, float b, float s) { return a + (b - a) * s; }

// Trilinear interpolation of the nodes at x. Rust twin: Volume::sample.
SPH_DEVICE float volume_sample(const RenderParams& p, const float* values, float3 x) {
    long long c[3];
    float f[3];
    volume_cell(p, x, c, f);
#define RENDER_N(dx, dy, dz) volume_node(p, values, c[0] + dx, c[1] + dy, c[2] + dz)
    const float x00 = lerp1(RENDER_N(0, 0, 0), RENDER_N(1, 0, 0), f[0]);
    const float x10 = lerp1(RENDER_N(0, 1, 0), RENDER_N(1, 1, 0), f[0]);
    const float x01 = lerp1(RENDER_N(0, 0, 1), RENDER_N(1, 0, 1), f[0]);
    const float x11 = lerp1(RENDER_N(0, 1, 1), RENDER_N(1, 1, 1), f[0]);
#undef RENDER_N
    return lerp1(lerp1(x00, x10, f[1]), lerp1(x01, x11, f[1]), f[2]);
}

// The gradient by central differences one voxel apart. Rust twin: Volume::gradient.
SPH_DEVICE float3 volume_gradient(const RenderParams& p, const float* values, float3 x) {
    float3 g;
    for (unsigned int a = 0; a < 3; ++a) {
        float3 lo = x, hi = x;
        set_comp(lo, a, comp(x, a) - p.voxel);
        set_comp(hi, a, comp(x, a) + p.voxel);
        set_comp(g, a, (volume_sample(p, values, hi) - volume_sample(p, values, lo)) / (2.0f * p.voxel));
    }
    return g;
}

// The brick holding x and its node range; false outside the volume's cells. Rust twin: Volume::brick.
SPH_DEVICE bool volume_brick(const RenderParams& p, const float2* ranges, float3 x, unsigned int& index, float2& range) {
    long long c[3];
    float f[3];
    volume_cell(p, x, c, f);
    for (unsigned int a = 0; a < 3; ++a) {
        if (c[a] < 0 || c[a] + 1 >= p.dims[a]) {
            return false;
        }
    }
    index = (unsigned int)(c[0] / RENDER_BRICK) +
            p.bricks[0] * ((unsigned int)(c[1] / RENDER_BRICK) + p.bricks[1] * (unsigned int)(c[2] / RENDER_BRICK));
    range = ranges[index];
    return true;
}

// The world box of a brick. Rust twin: Volume::brick_box.
SPH_DEVICE void volume_brick_box(const RenderParams& p, unsigned int index, float3& lo, float3& hi) {
    const unsigned int b[3] = {index % p.bricks[0], (index / p.bricks[0]) % p.bricks[1],
                               index / (p.bricks[0] * p.bricks[1])};
    for (unsigned int a = 0; a < 3; ++a) {
        set_comp(lo, a, (float)(p.first[a] + (long long)(b[a] * RENDER_BRICK)) * p.voxel);
        set_comp(hi, a, (float)(p.first[a] + (long long)((b[a] + 1) * RENDER_BRICK)) * p.voxel);
    }
}

// Rust twin: Volume::build (the scatter): each particle adds m W(|x_node - x|) to the nodes
// within its support. The positions are float4 (a solver's buffer, w unread); a particle farther
// than the support from every node, or not finite, adds nothing and is skipped before its node
// range is converted to integers (the host filters its particles the same way: `halo`).
extern "C" __global__ void render_scatter(const RenderParams p, const RenderScatterArgs args) {
    SPH_BIND(RenderScatterArgs, args);
    const unsigned int i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= p.n) {
        return;
    }
    const float4 q = positions[i];
    const float x[3] = {q.x, q.y, q.z};
    for (unsigned int a = 0; a < 3; ++a) {
        const float first = (float)p.first[a] * p.voxel - p.support;
        const float last = (float)(p.first[a] + (long long)p.dims[a] - 1) * p.voxel + p.support;
        if (!(x[a] >= first && x[a] <= last)) {
            return;
        }
    }
    long long lo[3], hi[3];
    for (unsigned int a = 0; a < 3; ++a) {
        // One node wider than the support on each side; the r2 test decides.
        lo[a] = max((long long)floorf((x[a] - p.support) / p.voxel) - p.first[a], 0ll);
        hi[a] = min((long long)ceilf((x[a] + p.support) / p.voxel) - p.first[a], (long long)p.dims[a] - 1);
    }
    for (long long z = lo[2]; z <= hi[2]; ++z) {
        const float dz = (float)(p.first[2] + z) * p.voxel - x[2];
        for (long long y = lo[1]; y <= hi[1]; ++y) {
            const float dy = (float)(p.first[1] + y) * p.voxel - x[1];
            const size_t row = ((size_t)z * p.dims[1] + (size_t)y) * p.dims[0];
            for (long long xi = lo[0]; xi <= hi[0]; ++xi) {
                const float dx = (float)(p.first[0] + xi) * p.voxel - x[0];
                const float r2 = dx * dx + dy * dy + dz * dz;
                if (r2 < p.support2) {
                    atomicAdd(&values[row + (size_t)xi], p.mass * kernel_w(r2));
                }
            }
        }
    }
}

// The least and largest node value of each brick's cells. Rust twin: Volume::build (brick_range).
extern "C" __global__ void render_bricks(const RenderParams p, const RenderBricksArgs args) {
    SPH_BIND(RenderBricksArgs, args);
    const unsigned int b = blockIdx.x * blockDim.x + threadIdx.x;
    if (b >= p.bricks[0] * p.bricks[1] * p.bricks[2]) {
        return;
    }
    const unsigned int c[3] = {b % p.bricks[0], (b / p.bricks[0]) % p.bricks[1], b / (p.bricks[0] * p.bricks[1])};
    unsigned int from[3], to[3];
    for (unsigned int a = 0; a < 3; ++a) {
        from[a] = c[a] * RENDER_BRICK;
        to[a] = min((c[a] + 1) * RENDER_BRICK, p.dims[a] - 1);
    }
    float lo = RENDER_INF, hi = -RENDER_INF;
    for (unsigned int z = from[2]; z <= to[2]; ++z) {
        for (unsigned int y = from[1]; y <= to[1]; ++y) {
            for (unsigned int x = from[0]; x <= to[0]; ++x) {
                const float v = values[((size_t)z * p.dims[1] + y) * p.dims[0] + x];
                lo = fminf(lo, v);
                hi = fmaxf(hi, v);
            }
        }
    }
    ranges[b] = make_float2(lo, hi);
}

// ---------------------------------------------------------------------------------------------
// The environment. Rust twin: render::environment::Environment.

__constant__ const float RENDER_SKY_HORIZON[3] = {0.85f, 0.89f, 0.93f};
__constant__ const float RENDER_SKY_ZENITH[3] = {0.33f, 0.52f, 0.80f};
__constant__ const float RENDER_GROUND[3] = {0.42f, 0.41f, 0.40f};
__constant__ const float RENDER_WALL[3] = {0.78f, 0.78f, 0.76f};
__constant__ const float RENDER_CHECKER[2][3] = {{0.86f, 0.86f, 0.84f}, {0.36f, 0.37f, 0.40f}};
__constant__ const float RENDER_SOLID[3] = {0.72f, 0.45f, 0.30f};

struct Surface {
    float t;
    float3 normal;
    float3 colour;
};

// Rust twin: Environment::lambert.
SPH_DEVICE float env_lambert(const RenderParams& p, float3 normal) {
    return RENDER_AMBIENT + (1.0f - RENDER_AMBIENT) * fmaxf(dot3(normal, v3(p.light)), 0.0f);
}

// Rust twin: Environment::sky.
SPH_DEVICE float3 env_sky(const RenderParams& p, float3 dir) {
    const float elevation = comp(dir, p.up_axis) * p.up_sign;
    if (elevation < 0.0f) {
        return v3(RENDER_GROUND);
    }
    return mix3(v3(RENDER_SKY_HORIZON), v3(RENDER_SKY_ZENITH), sqrtf(elevation));
}

// Rust twin: Tank::checker.
SPH_DEVICE float3 env_checker(const RenderParams& p, float3 x, unsigned int axis) {
    const unsigned int u = (axis + 1) % 3, v = (axis + 2) % 3;
    const long long cu = (long long)floorf((comp(x, u) - p.tank_min[u]) / p.square);
    const long long cv = (long long)floorf((comp(x, v) - p.tank_min[v]) / p.square);
    const long long parity = ((cu + cv) % 2 + 2) % 2;
    return v3(RENDER_CHECKER[parity]);
}

// The nearest surface along o + t d, t > 0. Rust twin: Environment::hit.
SPH_DEVICE bool env_hit(const RenderParams& p, const float* solids, float3 o, float3 d, Surface& best) {
    bool found = false;
    float near, far;
    unsigned int axis, side;
    for (unsigned int s = 0; s < p.solids; ++s) {
        const float3 mn = make_float3(solids[6 * s], solids[6 * s + 1], solids[6 * s + 2]);
        const float3 mx = make_float3(solids[6 * s + 3], solids[6 * s + 4], solids[6 * s + 5]);
        if (slab(o, d, mn, mx, near, far, axis, side)) {
            const float3 x = along3(o, d, near);
            // The entry face: the axis where the point lies on the box surface (the first of equals).
            unsigned int entry = 0;
            float closest = RENDER_INF;
            for (unsigned int a = 0; a < 3; ++a) {
                const float dist = fminf(fabsf(comp(x, a) - comp(mn, a)), fabsf(comp(x, a) - comp(mx, a)));
                if (dist < closest) {
                    closest = dist;
                    entry = a;
                }
            }
            if (near > 0.0f && (!found || near < best.t)) {
                float3 normal = make_float3(0.0f, 0.0f, 0.0f);
                set_comp(normal, entry, signbit(comp(d, entry)) ? 1.0f : -1.0f);
                best = {near, normal, v3(RENDER_SOLID)};
                found = true;
            }
        }
    }
    if (p.has_tank && slab(o, d, v3(p.tank_min), v3(p.tank_max), near, far, axis, side)) {
        const unsigned int face = 2 * axis + side;
        if ((p.closed >> face) & 1u && far > 0.0f && (!found || far < best.t)) {
            float3 normal = make_float3(0.0f, 0.0f, 0.0f);
            set_comp(normal, axis, side == 1 ? -1.0f : 1.0f);
            const float3 colour = face == p.floor_face ? env_checker(p, along3(o, d, far), axis) : v3(RENDER_WALL);
            best = {far, normal, colour};
            found = true;
        }
    }
    return found;
}

// Rust twin: Environment::shade.
SPH_DEVICE float3 env_shade(const RenderParams& p, const float* solids, float3 o, float3 d) {
    Surface s;
    if (env_hit(p, solids, o, d, s)) {
        return scale3(s.colour, env_lambert(p, s.normal));
    }
    return env_sky(p, d);
}

// ---------------------------------------------------------------------------------------------
// Rays. Rust twin: render::trace::Tracer (on one rank: no ray leaves).

struct Scene3 {
    const RenderParams& p;
    const float* values;
    const float2* ranges;
    const float* solids;
};

// Rust twin: Tracer::spawn.
SPH_DEVICE Ray tracer_spawn(const Scene3& s, float3 o, float3 d, float3 weight, unsigned int remaining, bool inside) {
    Ray r = {o, d, weight, 0.0f, 0.0f, 0u, remaining, inside};
    float near, far;
    unsigned int axis, side;
    if (s.p.has_fluid && slab(o, d, v3(s.p.march_min), v3(s.p.march_max), near, far, axis, side)) {
        Surface hit;
        const float surface = env_hit(s.p, s.solids, o, d, hit) ? hit.t : RENDER_INF;
        r.t_start = fmaxf(near, 0.0f);
        r.t_limit = fmaxf(fminf(far, surface), r.t_start);
    }
    return r;
}

// Rust twin: Tracer::t.
SPH_DEVICE float tracer_t(const Scene3& s, const Ray& r, unsigned int k) {
    return fminf(r.t_start + (float)k * s.p.dt, r.t_limit);
}

// Rust twin: Tracer::crossed.
SPH_DEVICE bool tracer_crossed(const Scene3& s, const Ray& r, float density) {
    return r.inside ? density < s.p.threshold : density >= s.p.threshold;
}

// Empty-space skipping: the last step still in an empty brick. Rust twin: Tracer::skip.
SPH_DEVICE bool tracer_skip(const Scene3& s, const Ray& r, float t_k, unsigned int& skip_to) {
    unsigned int brick;
    float2 range;
    if (!volume_brick(s.p, s.ranges, along3(r.origin, r.dir, t_k), brick, range)) {
        return false;
    }
    const bool empty = r.inside ? range.x >= s.p.threshold : range.y < s.p.threshold;
    if (!empty) {
        return false;
    }
    float3 lo, hi;
    volume_brick_box(s.p, brick, lo, hi);
    float near, exit;
    unsigned int axis, side;
    if (!slab(r.origin, r.dir, lo, hi, near, exit, axis, side)) {
        return false;
    }
    // Rust's `as u32` saturates: so does the clamp.
    const float steps = fminf(fmaxf(floorf((fminf(exit, r.t_limit) - r.t_start) / s.p.dt), 0.0f), 4294967040.0f);
    unsigned int k = (unsigned int)steps;
    while (k > r.k) {
        unsigned int b;
        float2 unused;
        if (volume_brick(s.p, s.ranges, along3(r.origin, r.dir, tracer_t(s, r, k)), b, unused) && b == brick) {
            skip_to = k;
            return true;
        }
        k -= 1;
    }
    return false;
}

// Marches r to the surface (true, at t) or to the end of its range (false). Rust twin: Tracer::march.
SPH_DEVICE bool tracer_march(const Scene3& s, Ray& r, float& t) {
    for (;;) {
        const float t_k = tracer_t(s, r, r.k);
        if (t_k >= r.t_limit) {
            return false;
        }
        const float t_next = tracer_t(s, r, r.k + 1);
        unsigned int skip_to;
        if (tracer_skip(s, r, t_k, skip_to)) {
            r.k = skip_to;
            continue;
        }
        if (tracer_crossed(s, r, volume_sample(s.p, s.values, along3(r.origin, r.dir, t_next)))) {
            float lo = t_k, hi = t_next;
            for (int b = 0; b < RENDER_BISECTIONS; ++b) {
                const float mid = 0.5f * (lo + hi);
                if (tracer_crossed(s, r, volume_sample(s.p, s.values, along3(r.origin, r.dir, mid)))) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            t = 0.5f * (lo + hi);
            return true;
        }
        r.k += 1;
    }
}

// Rust twin: Tracer::normal.
SPH_DEVICE float3 tracer_normal(const Scene3& s, float3 x, float3 dir) {
    const float3 g = volume_gradient(s.p, s.values, x);
    return dot3(g, g) > 0.0f ? normalize3(scale3(g, -1.0f)) : scale3(dir, -1.0f);
}

// Rust twin: Tracer::diffuse.
SPH_DEVICE float3 tracer_diffuse(const Scene3& s, float3 normal, float3 dir) {
    const float3 facing = dot3(normal, dir) > 0.0f ? scale3(normal, -1.0f) : normal;
    return scale3(v3(s.p.colour), env_lambert(s.p, facing));
}

// Beer-Lambert absorption inside the fluid. Rust twin: Tracer::absorbed.
SPH_DEVICE float3 tracer_absorbed(const Scene3& s, const Ray& r, float t) {
    if (!r.inside) {
        return r.weight;
    }
    const float d = t / s.p.absorption_length;
    return make_float3(r.weight.x * powf(fmaxf(s.p.colour[0], 1e-3f), d),
                       r.weight.y * powf(fmaxf(s.p.colour[1], 1e-3f), d),
                       r.weight.z * powf(fmaxf(s.p.colour[2], 1e-3f), d));
}

SPH_DEVICE float pow5(float x) {
    const float x2 = x * x;
    return x2 * x2 * x;
}

// The reflected and refracted rays at x with outward normal, Schlick's (1994) reflectance.
// Rust twin: Tracer::split.
SPH_DEVICE void tracer_split(const Scene3& s, const Ray& r, float3 x, float3 normal, float3 weight, Ray* stack,
                             unsigned int& top) {
    const bool inside = r.inside;
    const float n = s.p.refractive_index;
    const float3 facing = inside ? scale3(normal, -1.0f) : normal;
    const float eta = inside ? n : 1.0f / n;
    const float cos_i = fminf(fmaxf(-dot3(r.dir, facing), 0.0f), 1.0f);
    const float3 reflected = normalize3(along3(r.dir, facing, 2.0f * cos_i));
    const float k = 1.0f - eta * eta * (1.0f - cos_i * cos_i);
    const float q = (n - 1.0f) / (n + 1.0f);
    const float r0 = q * q;
    float reflectance = 1.0f;
    float3 refracted = make_float3(0.0f, 0.0f, 0.0f);
    if (k >= 0.0f) {
        const float cos_t = sqrtf(k);
        const float c = inside ? cos_t : cos_i;
        reflectance = r0 + (1.0f - r0) * pow5(1.0f - c);
        refracted = normalize3(along3(scale3(r.dir, eta), facing, eta * cos_i - cos_t));
    }
    const float offset = RENDER_OFFSET_VOXELS * s.p.voxel;
    for (int which = 0; which < 2; ++which) {
        if (which == 1 && k < 0.0f) {
            break;
        }
        const float share = which == 0 ? reflectance : 1.0f - reflectance;
        const bool into = which == 0 ? inside : !inside;
        const float3 w = scale3(weight, share);
        if (w.x >= RENDER_MIN_WEIGHT || w.y >= RENDER_MIN_WEIGHT || w.z >= RENDER_MIN_WEIGHT) {
            const float3 side = into == inside ? facing : scale3(facing, -1.0f);
            const float3 origin = along3(x, side, offset);
            stack[top++] = tracer_spawn(s, origin, which == 0 ? reflected : refracted, w, r.remaining - 1, into);
        }
    }
}

// The primary ray's direction through pixel `index`. Rust twin: render::camera::Camera::direction.
SPH_DEVICE float3 camera_direction(const RenderParams& p, unsigned int index) {
    const unsigned int i = index % p.width, j = index / p.width;
    const float aspect = (float)p.width / (float)p.height;
    const float x = (2.0f * ((float)i + 0.5f) / (float)p.width - 1.0f) * p.tan_half * aspect;
    const float y = (1.0f - 2.0f * ((float)j + 0.5f) / (float)p.height) * p.tan_half;
    return normalize3(along3(along3(v3(p.forward), v3(p.right), x), v3(p.up), y));
}

// The sRGB encoding of a linear value (IEC 61966-2-1) to 8 bits. Rust twin: render::image::encode.
SPH_DEVICE unsigned char srgb8(float linear) {
    const float c = fminf(fmaxf(linear, 0.0f), 1.0f);
    const float s = c <= 0.0031308f ? 12.92f * c : 1.055f * powf(c, 1.0f / 2.4f) - 0.055f;
    return (unsigned char)floorf(s * 255.0f + 0.5f);
}

// One pixel: its light, 8-bit sRGB into rgb[3 pixel ..]. Rust twins: render::raytrace with
// Tracer::follow (mode raytrace), render::diffuse (mode diffuse), on one rank.
extern "C" __global__ void render_trace(const RenderParams p, const RenderTraceArgs args) {
    SPH_BIND(RenderTraceArgs, args);
    const unsigned int pixel = blockIdx.x * blockDim.x + threadIdx.x;
    if (pixel >= p.width * p.height) {
        return;
    }
    const Scene3 s = {p, values, ranges, solids};
    const float3 eye = v3(p.eye);
    const float3 dir = camera_direction(p, pixel);
    float3 light = make_float3(0.0f, 0.0f, 0.0f);
    if (p.mode == RENDER_DIFFUSE) {
        Ray r = tracer_spawn(s, eye, dir, make_float3(1.0f, 1.0f, 1.0f), 0u, false);
        float t;
        light = tracer_march(s, r, t) ? tracer_diffuse(s, tracer_normal(s, along3(r.origin, r.dir, t), r.dir), r.dir)
                                      : env_shade(p, solids, eye, dir);
    } else {
        Ray stack[RENDER_STACK];
        unsigned int top = 0;
        stack[top++] = tracer_spawn(s, eye, dir, make_float3(1.0f, 1.0f, 1.0f), p.depth, false);
        while (top > 0) {
            Ray r = stack[--top];
            float t;
            if (!tracer_march(s, r, t)) {
                const float3 w = tracer_absorbed(s, r, r.t_limit);
                const float3 c = mul3(w, env_shade(p, solids, r.origin, r.dir));
                light = make_float3(light.x + c.x, light.y + c.y, light.z + c.z);
                continue;
            }
            const float3 x = along3(r.origin, r.dir, t);
            const float3 normal = tracer_normal(s, x, r.dir);
            const float3 weight = tracer_absorbed(s, r, t);
            if (r.remaining == 0) {
                const float3 c = mul3(weight, tracer_diffuse(s, normal, r.dir));
                light = make_float3(light.x + c.x, light.y + c.y, light.z + c.z);
                continue;
            }
            tracer_split(s, r, x, normal, weight, stack, top);
        }
    }
    rgb[3 * pixel] = srgb8(light.x);
    rgb[3 * pixel + 1] = srgb8(light.y);
    rgb[3 * pixel + 2] = srgb8(light.z);
}
