// No body force (SPH_GRAVITY 0). Rust twin: physics::body_force::NoGravity.

SPH_DEVICE float3 body_accel() { return make_float3(0.0f, 0.0f, 0.0f); }
