// Probes and derived fields: the pressure field (for snapshots), the surge front and water height
// (maxima over particles with neighbours), the kinetic energy, the SPH-interpolated pressure at a
// point and the summed density along a wave gauge's line. Each reduces into Scalars::probe_* (reset by integrate.cu's reset_scalars).

#include "common.cuh"

// p_i = p(rho_i). Rust twin: the pressure written by backend::cpu::CpuSolver::density.
extern "C" __global__ void pressure_field(const StepParams p, const PressureFieldArgs args) {
    SPH_BIND(PressureFieldArgs, args);
    const unsigned int i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i < p.n) {
        out[i] = eos_pressure(rho[i]);
    }
}

// Mode 0 (surge front): max over particles with neighbours of x[axis].
// Mode 1 (water height): the same max of up_sign x[up], over particles with |x[axis] - at| <= half.
// Rust twins: backend::cpu::CpuSolver::surge_front and ::water_height (before the offsets the
// host adds).
extern "C" __global__ void max_coordinate(const StepParams p, const MaxCoordinateArgs args) {
    SPH_BIND(MaxCoordinateArgs, args);
    unsigned int best = ordered_key(-__int_as_float(0x7f800000));
    for (unsigned int i = blockIdx.x * blockDim.x + threadIdx.x; i < p.n; i += gridDim.x * blockDim.x) {
        const float4 x4 = pos[i];
        if (neighbours[i] == 0u || is_ghost(x4)) {
            continue;
        }
        const float x[3] = {x4.x, x4.y, x4.z};
        float value;
        if (mode == 0) {
            value = x[axis];
        } else {
            if (!(fabsf(x[axis] - at) <= half)) {
                continue;
            }
            value = up_sign * x[up];
        }
        if (!isnan(value)) {
            best = max(best, ordered_key(value));
        }
    }
    best = warp_max(best);
    if ((threadIdx.x & 31u) == 0) {
        atomicMax(&out->probe_max, best);
    }
}

// Total kinetic energy sum 1/2 m |v|^2 in double precision.
// Rust twin: the kinetic-energy probe of backend::cpu::CpuSolver::probe.
extern "C" __global__ void kinetic_energy(const StepParams p, const KineticEnergyArgs args) {
    SPH_BIND(KineticEnergyArgs, args);
    double sum = 0.0;
    for (unsigned int i = blockIdx.x * blockDim.x + threadIdx.x; i < p.n; i += gridDim.x * blockDim.x) {
        if (is_ghost(pos[i])) {
            continue;
        }
        const float3 v = vel[i];
        sum += 0.5 * (double)SPH_MASS * (double)dot3(v, v);
    }
    sum = warp_sum(sum);
    if ((threadIdx.x & 31u) == 0) {
        atomicAdd(&out->probe_sum, sum);
    }
}

// Calls f(j, r2) for each point j of `points` in [begin, end) within the support of q, the
// block's threads striding over the range: the loop of the probes that give one point a block.
// Rust twin: backend::cpu::CpuSolver::near_point
template <typename F>
SPH_DEVICE void for_each_within(float3 q, unsigned int begin, unsigned int end, const float4* __restrict__ points,
                                F f) {
    for (unsigned int j = begin + threadIdx.x; j < end; j += blockDim.x) {
        const float3 d = sub3(q, xyz(points[j]));
        const float r2 = dot3(d, d);
        if (r2 < SPH_SUPPORT2) {
            f(j, r2);
        }
    }
}

// Shepard-normalised interpolation at a point: numerator and denominator, one block. `what` < 0:
// pressure, of the fluid particles (volume m / rho_j) and with `with_walls` (extrapolated wall
// pressures) of the boundary particles (volume Psi_b / rho0, pressure p_b), so a point on a wall
// face reads both; `what` = 0, 1, 2: that velocity component of the fluid particles.
// Rust twin: backend::cpu::CpuSolver::sample_at
extern "C" __global__ void sample_at(const StepParams p, const SampleAtArgs args) {
    SPH_BIND(SampleAtArgs, args);
    const float3 at = make_float3(x, y, z);
    const CellPos cell = locate(at, p);
    double num = 0.0;
    double den = 0.0;
    for_each_fluid_range(at, cell, start, second, p, [&](float3 q, unsigned int begin, unsigned int end) {
        for_each_within(q, begin, end, pos, [&](unsigned int j, float r2) {
            const double wv = (double)(SPH_MASS * kernel_w(r2) / rho[j]);
            const float3 v = vel[j];
            const float value = what < 0 ? eos_pressure(rho[j]) : what == 0 ? v.x : what == 1 ? v.y : v.z;
            num += wv * (double)value;
            den += wv;
        });
    });
    if (what < 0 && with_walls) {
        for_each_range(at, cell, boundary_start, p.boundary_cell_mask, p,
                       [&](float3 q, unsigned int begin, unsigned int end) {
                           for_each_within(q, begin, end, boundary, [&](unsigned int j, float r2) {
                               const double wv = (double)(boundary[j].w * kernel_w(r2) / SPH_REST_DENSITY);
                               num += wv * (double)wall[j].x;
                               den += wv;
                           });
                       });
    }
    num = warp_sum(num);
    den = warp_sum(den);
    if ((threadIdx.x & 31u) == 0) {
        atomicAdd(&out->probe_sum, num);
        atomicAdd(&out->probe_weight, den);
    }
}

// The summed density at the points of a wave gauge's line, one block per point: point k is
// (x, y, z) + k step along axis `up`; fluid m W and, with `with_boundary`, boundary Psi_b W, as
// density.cu's summation. `out` holds one double per point, zeroed before.
// Rust twin: backend::cpu::CpuSolver::density_at
extern "C" __global__ void density_along(const StepParams p, const DensityAlongArgs args) {
    SPH_BIND(DensityAlongArgs, args);
    float point[3] = {x, y, z};
    point[up] += (float)blockIdx.x * step;
    const float3 at = make_float3(point[0], point[1], point[2]);
    const CellPos cell = locate(at, p);
    double rho = 0.0;
    for_each_fluid_range(at, cell, start, second, p, [&](float3 q, unsigned int begin, unsigned int end) {
        for_each_within(q, begin, end, pos, [&](unsigned int, float r2) { rho += (double)(SPH_MASS * kernel_w(r2)); });
    });
    if (with_boundary) {
        for_each_range(at, cell, boundary_start, p.boundary_cell_mask, p,
                       [&](float3 q, unsigned int begin, unsigned int end) {
                           for_each_within(q, begin, end, boundary, [&](unsigned int j, float r2) {
                               rho += (double)(boundary[j].w * kernel_w(r2));
                           });
                       });
    }
    rho = warp_sum(rho);
    if ((threadIdx.x & 31u) == 0) {
        atomicAdd(&out[blockIdx.x], rho);
    }
}

// A region fluid must not enter, from scene::geometry::walls (Rust twin: geometry::WallBox, the
// same layout): a box, its sides possibly infinite, with the faces that meet the fluid in `faces`
// (bit 2 axis for the lower face, 2 axis + 1 for the upper).
struct WallBox {
    float min[3];
    float max[3];
    unsigned int faces;
};

// How deep x is in the box, 0 outside. Rust twin: geometry::WallBox::depth.
SPH_DEVICE float wall_box_depth(const WallBox& w, const float x[3]) {
    float depth = __int_as_float(0x7f800000);
    for (int a = 0; a < 3; ++a) {
        if (!(w.min[a] < x[a] && x[a] < w.max[a])) {
            return 0.0f;
        }
        if (w.faces & (1u << (2 * a))) {
            depth = fminf(depth, x[a] - w.min[a]);
        }
        if (w.faces & (1u << (2 * a + 1))) {
            depth = fminf(depth, w.max[a] - x[a]);
        }
    }
    return isinf(depth) ? 0.0f : depth;
}

// Owned fluid particles deeper than `leak` in a wall (counted into probe_sum) and the deepest
// depth (probe_max). Rust twin: backend::cpu::CpuSolver::wall_depths.
extern "C" __global__ void wall_depths(const StepParams p, const WallDepthsArgs args) {
    SPH_BIND(WallDepthsArgs, args);
    unsigned int deepest = ordered_key(0.0f);
    unsigned long long leaked = 0ull;
    for (unsigned int i = blockIdx.x * blockDim.x + threadIdx.x; i < p.n; i += gridDim.x * blockDim.x) {
        const float4 x4 = pos[i];
        if (is_ghost(x4)) {
            continue;
        }
        const float x[3] = {x4.x, x4.y, x4.z};
        float depth = 0.0f;
        for (int w = 0; w < n_walls; ++w) {
            depth = fmaxf(depth, wall_box_depth(walls[w], x));
        }
        leaked += depth > leak ? 1ull : 0ull;
        deepest = max(deepest, ordered_key(depth));
    }
    deepest = warp_max(deepest);
    leaked = warp_sum(leaked);
    if ((threadIdx.x & 31u) == 0) {
        atomicMax(&out->probe_max, deepest);
        atomicAdd(&out->probe_sum, (double)leaked);
    }
}
