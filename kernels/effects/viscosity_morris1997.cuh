// Laminar viscosity of Morris et al. 1997 (their eq. 8 with mu_i = mu_j = mu):
// a_i = sum_j m_j 2 mu / (rho_i rho_j) (x_ij . grad W_ij) / (r^2 + 0.01 h^2) v_ij, h = H / 2,
// with x_ij . grad W_ij = F r^2 (grad W = F x_ij).
// Rust twin: physics::viscosity::Morris1997::accel (which emits SPH_VISCOSITY_TWO_MU, _EPS_H2).

SPH_DEVICE float3 viscosity_accel(const Pair& p) {
    const float c = p.mass_j * SPH_VISCOSITY_TWO_MU * p.grad_factor * p.r2 / (p.rho_i * p.rho_j * (p.r2 + SPH_VISCOSITY_EPS_H2));
    return make_float3(c * p.vij.x, c * p.vij.y, c * p.vij.z);
}
