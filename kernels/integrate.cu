// The end of a step: the second half kick, the step guard and the reductions the run driver
// needs (max speed, max acceleration, max density, neighbour sum), with one atomic per block.

#include "common.cuh"

// Guard quantities. Rust twin: backend::cuda::params::quantity (backend::Quantity, 1-based).
#define SPH_Q_NONE 0u
#define SPH_Q_POSITION 1u
#define SPH_Q_VELOCITY 2u
#define SPH_Q_ACCELERATION 3u
#define SPH_Q_DENSITY 4u
#define SPH_Q_SPEED 5u

struct GuardResult {
    unsigned int quantity;
    float value;
    float limit;
};

SPH_DEVICE float first_non_finite(float3 v) {
    if (!isfinite(v.x)) {
        return v.x;
    }
    return isfinite(v.y) ? v.z : v.y;
}

// Rust twin: backend::cpu::CpuSolver::guard (one particle, same order of checks).
SPH_DEVICE GuardResult guard_check(float3 x, float3 v, float3 a, float rho) {
    const float nan = __int_as_float(0x7fc00000);
    if (!finite3(x)) {
        return {SPH_Q_POSITION, first_non_finite(x), nan};
    }
    if (!finite3(v)) {
        return {SPH_Q_VELOCITY, first_non_finite(v), nan};
    }
    if (!finite3(a)) {
        return {SPH_Q_ACCELERATION, first_non_finite(a), nan};
    }
    if (!isfinite(rho)) {
        return {SPH_Q_DENSITY, rho, nan};
    }
    if (rho > SPH_MAX_DENSITY) {
        return {SPH_Q_DENSITY, rho, SPH_MAX_DENSITY};
    }
    const float v2 = dot3(v, v);
    if (v2 > SPH_MAX_SPEED2) {
        return {SPH_Q_SPEED, sqrtf(v2), sqrtf(SPH_MAX_SPEED2)};
    }
    return {SPH_Q_NONE, 0.0f, 0.0f};
}

// Initial values of the reductions and of the probes.
// Rust twin: the identities of the folds in backend::cpu::CpuSolver::reductions and ::probe.
extern "C" __global__ void reset_scalars(const ResetScalarsArgs args) {
    SPH_BIND(ResetScalarsArgs, args);
    out->max_speed2 = ordered_key(0.0f);
    out->max_accel2 = ordered_key(0.0f);
    out->max_density = ordered_key(0.0f);
    out->violator = SPH_NO_VIOLATION;
    out->neighbours = 0ull;
    out->quantity = SPH_Q_NONE;
    out->value = 0.0f;
    out->limit = 0.0f;
    out->probe_max = ordered_key(-__int_as_float(0x7f800000));
    out->probe_sum = 0.0;
    out->probe_weight = 0.0;
}

// v += dt/2 a (with SPH_FLAG_FINAL_KICK), the guard, and the reductions. A grid-stride loop over
// a grid of a few blocks per multiprocessor, so that the atomics stay few.
// Rust twins: backend::cpu::CpuSolver::kick, ::guard and ::reductions (NaN values are skipped
// like f32::max does).
extern "C" __global__ void finish_step(const StepParams p, const FinishStepArgs args) {
    SPH_BIND(FinishStepArgs, args);
    unsigned int max_v2 = ordered_key(0.0f);
    unsigned int max_a2 = ordered_key(0.0f);
    unsigned int max_rho = ordered_key(0.0f);
    unsigned int violator = SPH_NO_VIOLATION;
    unsigned long long nsum = 0ull;
    for (unsigned int i = blockIdx.x * blockDim.x + threadIdx.x; i < p.n; i += gridDim.x * blockDim.x) {
        float3 v = vel[i];
        const float3 a = acc[i];
        if (p.flags & SPH_FLAG_FINAL_KICK) {
            axpy3(v, p.half_dt, a);
            vel[i] = v;
        }
        const float4 x4 = pos[i];
        if (is_ghost(x4)) {
            continue;
        }
        const float rho_i = rho[i];
        if (guard_check(xyz(x4), v, a, rho_i).quantity != SPH_Q_NONE) {
            violator = min(violator, particle_id(x4));
        }
        const float v2 = dot3(v, v);
        const float a2 = dot3(a, a);
        if (!isnan(v2)) {
            max_v2 = max(max_v2, ordered_key(v2));
        }
        if (!isnan(a2)) {
            max_a2 = max(max_a2, ordered_key(a2));
        }
        if (!isnan(rho_i)) {
            max_rho = max(max_rho, ordered_key(rho_i));
        }
        nsum += neighbours[i];
    }
    __shared__ unsigned int s_max[3][SPH_BLOCK / 32];
    __shared__ unsigned int s_violator[SPH_BLOCK / 32];
    __shared__ unsigned long long s_sum[SPH_BLOCK / 32];
    const unsigned int lane = threadIdx.x & 31u;
    const unsigned int warp = threadIdx.x >> 5;
    max_v2 = warp_max(max_v2);
    max_a2 = warp_max(max_a2);
    max_rho = warp_max(max_rho);
    violator = warp_min(violator);
    nsum = warp_sum(nsum);
    if (lane == 0) {
        s_max[0][warp] = max_v2;
        s_max[1][warp] = max_a2;
        s_max[2][warp] = max_rho;
        s_violator[warp] = violator;
        s_sum[warp] = nsum;
    }
    __syncthreads();
    if (threadIdx.x == 0) {
        for (int w = 1; w < SPH_BLOCK / 32; ++w) {
            max_v2 = max(max_v2, s_max[0][w]);
            max_a2 = max(max_a2, s_max[1][w]);
            max_rho = max(max_rho, s_max[2][w]);
            violator = min(violator, s_violator[w]);
            nsum += s_sum[w];
        }
        atomicMax(&out->max_speed2, max_v2);
        atomicMax(&out->max_accel2, max_a2);
        atomicMax(&out->max_density, max_rho);
        if (violator != SPH_NO_VIOLATION) {
            atomicMin(&out->violator, violator);
        }
        atomicAdd(&out->neighbours, nsum);
    }
}

// The guard result of the particle whose id finish_step reported.
// Rust twin: backend::cpu::CpuSolver::guard (the GuardViolation it builds).
extern "C" __global__ void guard_detail(const StepParams p, const GuardDetailArgs args) {
    SPH_BIND(GuardDetailArgs, args);
    const unsigned int i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= p.n) {
        return;
    }
    const float4 x4 = pos[i];
    if (particle_id(x4) != out->violator) {
        return;
    }
    const GuardResult g = guard_check(xyz(x4), vel[i], acc[i], rho[i]);
    out->quantity = g.quantity;
    out->value = g.value;
    out->limit = g.limit;
}
