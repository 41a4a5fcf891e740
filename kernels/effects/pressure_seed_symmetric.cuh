// The seed's eq. 6 (Müller et al. 2003): C = (p_i + p_j) / (2 rho_i rho_j) in
// a_i += -m_j C grad W_ij. Rust twin: physics::pressure::SeedSymmetric.

SPH_DEVICE float pressure_pair(float p_i, float rho_i, float p_j, float rho_j) {
    return (p_i + p_j) / (2.0f * rho_i * rho_j);
}
