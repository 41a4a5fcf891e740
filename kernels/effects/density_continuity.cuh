// Continuity density with delta-SPH diffusion (Molteni & Colagrossi 2009; Antuono et al. 2010)
// and the hydrostatic correction of Fourtakas et al. 2019:
//   drho_i/dt = sum_j m v_ij . grad W_ij + sum_b Psi_b v_i . grad W_ib
//             + 2 delta h c0 sum_j psi_ij (x_ji . grad W_ij) / (r^2 + eta^2) m / rho_j,
//   psi_ij = (rho_j - rho_i) - rho0 g . x_ji / c0^2.
// Rust twins: physics::density::Continuity::{fluid_rate, boundary_rate} (which emit
// SPH_DIFFUSION, SPH_DIFFUSION_ETA2, SPH_HYDROSTATIC_*; SPH_MASS is Slot::Material's).

SPH_DEVICE float density_fluid_rate(float3 xij, float r2, float3 vij, float rho_i, float rho_j, float grad_factor) {
    const float convective = SPH_MASS * grad_factor * dot3(vij, xij);
    const float psi =
        (rho_j - rho_i) + (SPH_HYDROSTATIC_X * xij.x + SPH_HYDROSTATIC_Y * xij.y + SPH_HYDROSTATIC_Z * xij.z);
    const float diffusive = SPH_DIFFUSION * psi * (-grad_factor * r2) / (r2 + SPH_DIFFUSION_ETA2) * SPH_MASS / rho_j;
    return convective + diffusive;
}

SPH_DEVICE float density_boundary_rate(float psi, float3 vi, float3 xib, float grad_factor) {
    return psi * grad_factor * dot3(vi, xib);
}
