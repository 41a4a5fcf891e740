"""Lobovsky et al. (2014), H = 300 mm: a run's probes.csv against the measurements.

Usage: python3 compare.py RUN_DIR [RUN_DIR...]   (from reports/lobovsky-cpu/)

The checks suggested in ../../../shared/validation/README.md:
- water levels: mean absolute error of h/H over the largest measured level, t* in [0, 6], at
  each gauge against each measured series (the sample-and-hold value of the run at each
  measured t*);
- sensor 2 (downstream wall, z = 15 mm): impact onset (first t* with p* > 0.5; measured median
  2.47 +- 0.1) and the post-impact mean p* over t* in [3, 5] (measured band [0.51, 0.73]).
Single impact peaks are not compared (they depend on resolution and sound speed).
"""
import bisect
import csv
import math
import sys

H, G, RHO = 0.3, 9.81, 1000.0
DATA = "../../../shared/validation/"
GAUGES = {"H1": "H1_x0.300", "H2": "H2_x0.865", "H3": "H3_x1.114", "H4": "H4_x1.3625"}


def table(path):
    rows = [line for line in open(path) if not line.startswith("#")]
    return list(csv.DictReader(rows))


def at(ts, vs, t):
    """The last sample at or before t (probes are written every probe-interval)."""
    i = bisect.bisect_right(ts, t) - 1
    return vs[max(i, 0)]


def run(d):
    rows = table(f"{d}/probes.csv")
    tstar = [float(r["t"]) * math.sqrt(G / H) for r in rows]
    out = {"dir": d}
    levels = table(DATA + "lobovsky2014_H300_waterlevels.csv")
    for gauge, prefix in GAUGES.items():
        sim = [float(r[gauge]) / H for r in rows]
        errors = []
        for column in [c for c in levels[0] if c.startswith(prefix)]:
            pts = [(float(r["tstar"]), float(r[column])) for r in levels if r[column] != "" and float(r["tstar"]) <= 6.0]
            pts = [(t, h) for t, h in pts if t <= tstar[-1]]
            peak = max(h for _, h in pts)
            mae = sum(abs(at(tstar, sim, t) - h) for t, h in pts) / len(pts)
            errors.append(mae / peak)
        out[gauge] = errors
    p = [float(r["sensor2"]) / (RHO * G * H) for r in rows]
    out["onset"] = next((t for t, v in zip(tstar, p) if v > 0.5), None)
    window = [v for t, v in zip(tstar, p) if 3.0 <= t <= 5.0]
    out["mean35"] = sum(window) / len(window) if window else None
    band = table(DATA + "lobovsky2014_H300_sensor2_pressure_band.csv")
    out["onset_measured"] = next(float(r["tstar"]) for r in band if float(r["p50"]) > 0.5)
    return out


for d in sys.argv[1:]:
    r = run(d)
    gauges = ", ".join(f"{g} {' / '.join(f'{100 * e:.1f} %' for e in r[g])}" for g in GAUGES)
    onset = "never" if r["onset"] is None else f"{r['onset']:.3f}"
    mean = "n/a" if r["mean35"] is None else f"{r['mean35']:.3f}"
    print(f"{d}: level MAE / max level: {gauges}; sensor 2 onset t* {onset} (measured median {r['onset_measured']:.3f}), "
          f"mean p* over t* 3-5 {mean} (measured band 0.51-0.73)")
