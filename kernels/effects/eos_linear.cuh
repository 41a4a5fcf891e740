// The seed's eq. 7: p = k (rho - rho0), optionally clamped at 0.
// Rust twin: physics::eos::Linear (which emits SPH_EOS_STIFFNESS, SPH_EOS_CLAMP_NEGATIVE).

SPH_DEVICE float eos_pressure(float rho) {
    const float p = SPH_EOS_STIFFNESS * (rho - SPH_REST_DENSITY);
    return SPH_EOS_CLAMP_NEGATIVE ? fmaxf(p, 0.0f) : p;
}
