// Tait (Monaghan 1994; Becker & Teschner 2007): p = B ((rho / rho0)^gamma - 1), optionally
// clamped at 0.
// Rust twin: physics::eos::Tait (which emits SPH_EOS_TAIT_B, _GAMMA, _INV_REST_DENSITY,
// SPH_EOS_CLAMP_NEGATIVE).

SPH_DEVICE float eos_pressure(float rho) {
    const float p = SPH_EOS_TAIT_B * (powf(rho * SPH_EOS_TAIT_INV_REST_DENSITY, SPH_EOS_TAIT_GAMMA) - 1.0f);
    return SPH_EOS_CLAMP_NEGATIVE ? fmaxf(p, 0.0f) : p;
}

// (pressure, density) of a boundary particle whose extrapolated pressure is p:
// rho = rho0 (p / B + 1)^(1 / gamma), floored at rho0 / 2. Rust twin: physics::eos::Tait::state_at.
SPH_DEVICE float2 eos_state_at(float p) {
    const float q = SPH_EOS_CLAMP_NEGATIVE ? fmaxf(p, 0.0f) : p;
    const float ratio = powf(fmaxf(q * SPH_EOS_TAIT_INV_B + 1.0f, 0.0f), SPH_EOS_TAIT_INV_GAMMA);
    return make_float2(q, SPH_REST_DENSITY * fmaxf(ratio, 0.5f));
}
