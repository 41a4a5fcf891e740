// Wall pressure of Adami, Hu & Adams 2012 (eq. 27), static walls:
//   p_b = (sum_f p_f W_bf + g . sum_f rho_f (x_b - x_f) W_bf) / sum_f W_bf,
// then (p_b, rho_b) = eos_state_at(p_b). Rust twins: physics::wall::{WallSums, WallPressure::state}.

struct WallSums {
    float w;
    float pressure_w;
    float3 rho_r_w;
};

SPH_DEVICE void wall_sums_add(WallSums& s, float w, float p, float rho, float3 r_bf) {
    s.w += w;
    s.pressure_w += p * w;
    const float rw = rho * w;
    s.rho_r_w.x += rw * r_bf.x;
    s.rho_r_w.y += rw * r_bf.y;
    s.rho_r_w.z += rw * r_bf.z;
}

SPH_DEVICE float2 wall_state(const WallSums& s) {
    if (s.w <= 0.0f) {
        return eos_state_at(0.0f);
    }
    const float hydrostatic =
        SPH_WALL_BODY_X * s.rho_r_w.x + SPH_WALL_BODY_Y * s.rho_r_w.y + SPH_WALL_BODY_Z * s.rho_r_w.z;
    return eos_state_at((s.pressure_w + hydrostatic) / s.w);
}
