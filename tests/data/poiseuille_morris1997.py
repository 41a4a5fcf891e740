#!/usr/bin/env python3
"""Writes the analytic start-up Poiseuille flow of Morris, Fox & Zhu (1997), their eq. 21, as
the reference curves of experiments/poiseuille.kdl: fluid at rest between two plates z = 0 and
z = L, driven from t = 0 by a uniform acceleration F along x,

  u(z, t) = F z (L - z) / (2 nu)
            - sum_n 4 F L^2 / (nu pi^3 (2n+1)^3) sin(pi z (2n+1) / L) exp(-(2n+1)^2 pi^2 nu t / L^2),

with Morris's parameters L = 1e-3 m, nu = 1e-6 m^2/s, F = 1e-4 m/s^2 (u_max = F L^2 / (8 nu)
= 1.25e-5 m/s, Re = u_max L / nu = 0.0125). One file per probe height, in the experiment
metrics' normalised units: T = t sqrt(F / L), u / sqrt(F L). Run from the repository root:
python3 tests/data/poiseuille_morris1997.py
"""
import math

L, NU, F = 1e-3, 1e-6, 1e-4
T_END, DT = 0.6, 0.005
HEIGHTS = {"mid": 0.5, "quarter": 0.25}


def u(z, t, terms=200):
    steady = F * z * (L - z) / (2 * NU)
    transient = sum(
        4 * F * L**2 / (NU * math.pi**3 * (2 * n + 1) ** 3)
        * math.sin(math.pi * z * (2 * n + 1) / L)
        * math.exp(-((2 * n + 1) ** 2) * math.pi**2 * NU * t / L**2)
        for n in range(terms)
    )
    return steady - transient


for name, frac in HEIGHTS.items():
    with open(f"tests/data/poiseuille_morris1997_{name}.csv", "w") as f:
        f.write(f"# Morris et al. (1997) eq. 21: start-up Poiseuille flow at z = {frac} L, "
                f"L = {L} m, nu = {NU} m^2/s, F = {F} m/s^2 (tests/data/poiseuille_morris1997.py)\n")
        f.write("T,u\n")
        for k in range(round(T_END / DT) + 1):
            t = k * DT
            f.write(f"{t * math.sqrt(F / L):.6f},{u(frac * L, t) / math.sqrt(F * L):.8f}\n")
