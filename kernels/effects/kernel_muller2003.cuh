// Müller et al. 2003: poly6 for W, spiky for grad W.
// Rust twin: physics::kernels::Muller2003 (which emits SPH_KERNEL_H, _H2, _POLY6, _SPIKY, _R_MIN).

SPH_DEVICE float kernel_w(float r2) {
    const float d = fmaxf(SPH_KERNEL_H2 - r2, 0.0f);
    return SPH_KERNEL_POLY6 * d * d * d;
}

SPH_DEVICE float kernel_grad_factor(float r2) {
    const float r = sqrtf(r2);
    const float d = fmaxf(SPH_KERNEL_H - r, 0.0f);
    return SPH_KERNEL_SPIKY * d * d / fmaxf(r, SPH_KERNEL_R_MIN);
}
