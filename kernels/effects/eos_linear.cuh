// The seed's eq. 7: p = k (rho - rho0), optionally clamped at 0.
// Rust twin: physics::eos::Linear (which emits SPH_EOS_STIFFNESS, SPH_EOS_CLAMP_NEGATIVE).

SPH_DEVICE float eos_pressure(float rho) {
    const float p = SPH_EOS_STIFFNESS * (rho - SPH_REST_DENSITY);
    return SPH_EOS_CLAMP_NEGATIVE ? fmaxf(p, 0.0f) : p;
}

// (pressure, density) of a boundary particle whose extrapolated pressure is p: rho = rho0 + p / k,
// floored at rho0 / 2. Rust twin: physics::eos::Linear::state_at.
SPH_DEVICE float2 eos_state_at(float p) {
    const float q = SPH_EOS_CLAMP_NEGATIVE ? fmaxf(p, 0.0f) : p;
    return make_float2(q, fmaxf(SPH_REST_DENSITY + q / SPH_EOS_STIFFNESS, 0.5f * SPH_REST_DENSITY));
}
