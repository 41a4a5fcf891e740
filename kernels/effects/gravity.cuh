// A uniform body force. Rust twin: physics::body_force::Gravity (which emits SPH_GRAVITY_X/Y/Z).

SPH_DEVICE float3 body_accel() {
    return make_float3(SPH_GRAVITY_X, SPH_GRAVITY_Y, SPH_GRAVITY_Z);
}
