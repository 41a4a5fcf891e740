// Wendland C2 (Wendland 1995), smoothing length h = H / 2, q = r / h.
// Rust twin: physics::kernels::WendlandC2 (which emits SPH_KERNEL_INV_HS, _SIGMA, _GRAD).

SPH_DEVICE float kernel_w(float r2) {
    const float q = sqrtf(r2) * SPH_KERNEL_INV_HS;
    const float d = fmaxf(1.0f - 0.5f * q, 0.0f);
    const float d2 = d * d;
    return SPH_KERNEL_SIGMA * d2 * d2 * (2.0f * q + 1.0f);
}

SPH_DEVICE float kernel_grad_factor(float r2) {
    const float q = sqrtf(r2) * SPH_KERNEL_INV_HS;
    const float d = fmaxf(1.0f - 0.5f * q, 0.0f);
    return SPH_KERNEL_GRAD * d * d * d;
}
