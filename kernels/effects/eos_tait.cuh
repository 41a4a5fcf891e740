// Tait (Monaghan 1994; Becker & Teschner 2007): p = B ((rho / rho0)^gamma - 1), optionally
// clamped at 0.
// Rust twin: physics::eos::Tait (which emits SPH_EOS_TAIT_B, _GAMMA, _INV_REST_DENSITY,
// SPH_EOS_CLAMP_NEGATIVE).

SPH_DEVICE float eos_pressure(float rho) {
    const float p = SPH_EOS_TAIT_B * (powf(rho * SPH_EOS_TAIT_INV_REST_DENSITY, SPH_EOS_TAIT_GAMMA) - 1.0f);
    return SPH_EOS_CLAMP_NEGATIVE ? fmaxf(p, 0.0f) : p;
}
