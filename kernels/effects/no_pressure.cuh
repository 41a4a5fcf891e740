// No pressure force (SPH_PRESSURE 0): the force pass compiles its pressure terms out and the
// probes read p = 0. Rust twin: physics::eos::NoPressure.

SPH_DEVICE float eos_pressure(float) { return 0.0f; }
