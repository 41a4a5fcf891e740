// Artificial viscosity (Monaghan 1992), for approaching pairs only:
// Pi_ij = -alpha c h mu_ij / rho_bar, mu_ij = v_ij . x_ij / (r^2 + 0.01 h^2), a_i = -m_j Pi_ij grad W_ij.
// Rust twin: physics::viscosity::Artificial::accel (which emits SPH_VISCOSITY_ALPHA_C_H, _EPS_H2).

SPH_DEVICE float3 viscosity_accel(const Pair& p) {
    const float vx = p.vij.x * p.xij.x + p.vij.y * p.xij.y + p.vij.z * p.xij.z;
    if (vx >= 0.0f) {
        return make_float3(0.0f, 0.0f, 0.0f);
    }
    const float mu_ij = vx / (p.r2 + SPH_VISCOSITY_EPS_H2);
    const float pi_ij = -SPH_VISCOSITY_ALPHA_C_H * mu_ij / (0.5f * (p.rho_i + p.rho_j));
    const float c = -p.mass_j * pi_ij * p.grad_factor;
    return make_float3(c * p.xij.x, c * p.xij.y, c * p.xij.z);
}
