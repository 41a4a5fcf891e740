// Density (seed report eq. 2 with A = rho) with the boundary term of Akinci et al. 2012 (the
// pseudo-masses Psi_b = rho0 V_b ride in the w lane of the boundary float4s), or the continuity
// density with delta-SPH diffusion (SPH_CONTINUITY), and the fluid neighbour counts.

#include "common.cuh"

// rho_i = m sum_j W_ij + sum_b Psi_b W_ib, and the fluid neighbours within the support (self
// excluded; boundary particles are not counted). With SPH_CONTINUITY (physics::density) the
// density is state instead: rho_i = rho_state_i + dt drho_i/dt, the rate from the positions,
// the half-step velocities and every particle's rho_state (the solver copies rho back to the
// state after the pass).
// Rust twins: backend::cpu::CpuSolver::density and ::continuity_density (one particle; same loop
// order: fluid ranges, then boundary ranges; an overlapped step's two tables in turn).
extern "C" __global__ void density(const StepParams p, const DensityArgs args) {
    SPH_BIND(DensityArgs, args);
    const unsigned int i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= p.n) {
        return;
    }
    const float3 xi = xyz(pos[i]);
    if (!in_pass(i, xi, p.density_lo, p.density_hi, p)) {
        return;
    }
    const CellPos cell = locate(xi, p);
    unsigned int count = 0;
#if SPH_CONTINUITY
    const float3 vi = vel[i];
    const float rho_i = rho_state[i];
    float rate = 0.0f;
    ++count;  // itself, which the summed density's walk counts
    for_each_fluid_neighbour(i, xi, cell, pos, start, second, p, [&](unsigned int j, float3 xij, float r2) {
        ++count;
        rate += density_fluid_rate(xij, r2, sub3(vi, vel[j]), rho_i, rho_state[j], kernel_grad_factor(r2));
    });
#if SPH_BOUNDARY
    for_each_range(xi, cell, boundary_start, p.boundary_cell_mask, p,
                   [&](float3 q, unsigned int begin, unsigned int end) {
                       for (unsigned int j = begin; j < end; ++j) {
                           const float4 b = boundary[j];
                           const float3 xib = sub3(q, xyz(b));
                           const float r2 = dot3(xib, xib);
                           if (r2 < SPH_SUPPORT2) {
                               rate += density_boundary_rate(b.w, vi, xib, kernel_grad_factor(r2));
                           }
                       }
                   });
#endif
    rho[i] = rho_i + p.dt * rate;
#else
    float sum = 0.0f;
    for_each_fluid_range(xi, cell, start, second, p, [&](float3 q, unsigned int begin, unsigned int end) {
        for (unsigned int j = begin; j < end; ++j) {
            const float3 d = sub3(q, xyz(pos[j]));
            const float r2 = dot3(d, d);
            if (r2 < SPH_SUPPORT2) {
                sum += kernel_w(r2);
                ++count;
            }
        }
    });
    float rho_i = SPH_MASS * sum;
#if SPH_BOUNDARY
    for_each_range(xi, cell, boundary_start, p.boundary_cell_mask, p,
                   [&](float3 q, unsigned int begin, unsigned int end) {
                       for (unsigned int j = begin; j < end; ++j) {
                           const float4 b = boundary[j];
                           const float3 d = sub3(q, xyz(b));
                           const float r2 = dot3(d, d);
                           if (r2 < SPH_SUPPORT2) {
                               rho_i += b.w * kernel_w(r2);
                           }
                       }
                   });
#endif
    rho[i] = rho_i;
#endif
    neighbours[i] = count - 1u;
}
