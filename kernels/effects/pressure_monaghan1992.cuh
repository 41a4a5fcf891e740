// Monaghan 1992, momentum-conserving: C = p_i / rho_i^2 + p_j / rho_j^2 in
// a_i += -m_j C grad W_ij. Rust twin: physics::pressure::Monaghan1992.

SPH_DEVICE float pressure_pair(float p_i, float rho_i, float p_j, float rho_j) {
    return p_i / (rho_i * rho_i) + p_j / (rho_j * rho_j);
}
