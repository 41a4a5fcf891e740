// Cubic spline (Monaghan 1992) on the support radius, q = r / H.
// Rust twin: physics::kernels::CubicSpline (which emits SPH_KERNEL_INV_H, _SIGMA).

SPH_DEVICE float kernel_w(float r2) {
    const float q = sqrtf(r2) * SPH_KERNEL_INV_H;
    if (q <= 0.5f) {
        return SPH_KERNEL_SIGMA * (6.0f * q * q * (q - 1.0f) + 1.0f);
    } else if (q < 1.0f) {
        const float d = 1.0f - q;
        return SPH_KERNEL_SIGMA * 2.0f * d * d * d;
    }
    return 0.0f;
}

SPH_DEVICE float kernel_grad_factor(float r2) {
    const float r = sqrtf(r2);
    const float q = r * SPH_KERNEL_INV_H;
    const float s = SPH_KERNEL_SIGMA * SPH_KERNEL_INV_H;
    if (q <= 0.5f) {
        return s * SPH_KERNEL_INV_H * (18.0f * q - 12.0f);
    } else if (q < 1.0f) {
        const float d = 1.0f - q;
        return -6.0f * s * d * d / r;
    }
    return 0.0f;
}
