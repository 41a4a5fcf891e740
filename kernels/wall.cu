// Extrapolated wall pressures (Adami et al. 2012, physics::wall): each boundary particle's
// (p_b, rho_b) from the fluid around it, between the density and the force pass. Without
// SPH_WALL_PRESSURE (mirrored walls) the kernel is empty and never launched.

#include "common.cuh"

// Rust twin: backend::cpu::CpuSolver::wall_pressure (one boundary particle; same loop order: the
// fluid ranges; an overlapped step's two tables in turn).
extern "C" __global__ void wall_pressure(const StepParams p, const WallPressureArgs args) {
    SPH_BIND(WallPressureArgs, args);
#if SPH_WALL_PRESSURE
    const unsigned int b = blockIdx.x * blockDim.x + threadIdx.x;
    if (b >= p.n_boundary) {
        return;
    }
    const float3 xb = xyz(boundary[b]);
    if (!in_wall_pass(xb, p)) {
        return;
    }
    const CellPos cell = locate(xb, p);
    WallSums sums = {0.0f, 0.0f, make_float3(0.0f, 0.0f, 0.0f)};
    for_each_fluid_range(xb, cell, start, second, p, [&](float3 q, unsigned int begin, unsigned int end) {
        for (unsigned int j = begin; j < end; ++j) {
            const float3 r_bf = sub3(q, xyz(pos[j]));
            const float r2 = dot3(r_bf, r_bf);
            if (r2 < SPH_SUPPORT2) {
                const float rho_j = rho[j];
                wall_sums_add(sums, kernel_w(r2), eos_pressure(rho_j), rho_j, r_bf);
            }
        }
    });
    wall[b] = wall_state(sums);
#endif
}
