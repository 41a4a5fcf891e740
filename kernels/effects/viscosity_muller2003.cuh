// Seed eq. 8 (Müller et al. 2003) with the physical sign:
// a_i = mu / rho_i sum_j m_j (v_j - v_i) / rho_j lap W_ij, with the Müller et al. 2003
// viscosity-kernel Laplacian lap W = 45 / (pi H^6) (H - r).
// Rust twins: physics::kernels::ViscosityLaplacian::lap, physics::viscosity::Muller2003::accel
// (which emit SPH_VISCOSITY_LAP_H, _LAP_C, _MU).

SPH_DEVICE float viscosity_laplacian(float r2) {
    return SPH_VISCOSITY_LAP_C * fmaxf(SPH_VISCOSITY_LAP_H - sqrtf(r2), 0.0f);
}

SPH_DEVICE float3 viscosity_accel(const Pair& p) {
    const float c = -SPH_VISCOSITY_MU * p.mass_j * viscosity_laplacian(p.r2) / (p.rho_i * p.rho_j);
    return make_float3(c * p.vij.x, c * p.vij.y, c * p.vij.z);
}
