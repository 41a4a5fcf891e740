#!/usr/bin/env python3
"""Read what sph writes, from Python.

  read_results.py results reports/<experiment>/results.parquet
      per-point medians of step_seconds and wall_seconds, computed twice: with polars and with
      pandas (pyarrow engine); the two tables must agree.
  read_results.py probes RUN_DIR [--probe NAME] [--out PNG]
      RUN_DIR/probes.csv (column t, then one column per probe): a probe against time, plotted
      with matplotlib into a PNG (default ./probe-NAME.png, outside the run folder).
  read_results.py frames RUN_DIR [--time T]
      RUN_DIR/frames.pvd with pyvista: the times, then the particle count and point fields of the
      last frame (or of the frame at time T), for the fluid (part 0) and the walls (part 1).

Requirements: polars pandas pyarrow matplotlib pyvista (see docs/recipes/README.md). Each
subcommand imports only what it needs.
"""

import argparse
import sys
from pathlib import Path

# Columns that identify a point of an experiment's sweeps (one row per run; repeats share them).
POINT_KEYS = ["profile", "point_index", "point"]


def results(args):
    path = Path(args.parquet)

    # Key-value metadata of the file (sph adds its own, e.g. a checksum; readers ignore it).
    import pyarrow.parquet as pq

    meta = pq.read_metadata(path)
    kv = {k.decode(): v for k, v in (meta.metadata or {}).items() if k != b"ARROW:schema"}
    print(f"{path}: {meta.num_rows} rows, {meta.num_columns} columns")
    if kv:
        for k, v in kv.items():
            print(f"  metadata {k} = {v.decode(errors='replace')[:80]}")

    # polars
    import polars as pl

    df = pl.read_parquet(path)
    counts = df.group_by("status").len().sort("status")
    print("runs by status:", ", ".join(f"{s}: {n}" for s, n in counts.iter_rows()))
    ok = df.filter(pl.col("status") == "ok")
    by_polars = (
        ok.group_by(POINT_KEYS)
        .agg(
            pl.len().alias("runs"),
            (pl.col("step_seconds").median() * 1e3).alias("step_ms"),
            pl.col("wall_seconds").median().alias("wall_s"),
        )
        .sort(["profile", "point_index"])
    )
    print("\npolars: medians over the repeats of each point (status ok)")
    with pl.Config(tbl_rows=-1, fmt_str_lengths=60, tbl_hide_dataframe_shape=True):
        print(by_polars.select("point", "runs", "step_ms", "wall_s"))

    # pandas, through pyarrow
    import pandas as pd

    pdf = pd.read_parquet(path, engine="pyarrow")
    by_pandas = (
        pdf[pdf["status"] == "ok"]
        .groupby(POINT_KEYS, sort=True)
        .agg(runs=("step_seconds", "size"), step_s=("step_seconds", "median"), wall_s=("wall_seconds", "median"))
        .reset_index()
    )
    by_pandas["step_ms"] = by_pandas.pop("step_s") * 1e3
    print("\npandas: the same medians")
    with pd.option_context("display.max_rows", None, "display.width", 200, "display.max_colwidth", 60):
        print(by_pandas[["point", "runs", "step_ms", "wall_s"]].to_string(index=False))

    # The two must agree.
    a = by_polars.to_pandas()
    same = (
        len(a) == len(by_pandas)
        and list(a["point"]) == list(by_pandas["point"])
        and all(abs(x - y) <= 1e-12 * max(1.0, abs(y)) for x, y in zip(a["step_ms"], by_pandas["step_ms"]))
        and all(abs(x - y) <= 1e-12 * max(1.0, abs(y)) for x, y in zip(a["wall_s"], by_pandas["wall_s"]))
    )
    print(f"\npolars and pandas agree: {same} ({len(a)} points)")
    return 0 if same else 1


def probes(args):
    import pandas as pd

    run = Path(args.run_dir)
    csv = run / "probes.csv"
    df = pd.read_csv(csv)
    names = [c for c in df.columns if c != "t"]
    print(f"{csv}: {len(df)} samples, t = {df['t'].min():.6g} .. {df['t'].max():.6g} s, probes: {', '.join(names)}")
    if args.probe is None:
        return 0
    if args.probe not in names:
        print(f"no probe `{args.probe}` in {csv} (has: {', '.join(names)})", file=sys.stderr)
        return 2
    y = df[args.probe]
    print(f"{args.probe}: first {y.iloc[0]:.6g}, last {y.iloc[-1]:.6g}, min {y.min():.6g}, max {y.max():.6g}")

    import matplotlib

    matplotlib.use("Agg")  # no display needed
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(df["t"], y, lw=1.5)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(args.probe)
    ax.set_title(f"{args.probe} — {run}")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    # Not inside the run folder by default: sph refuses `--force` on a folder holding files it did
    # not write.
    out = Path(args.out) if args.out else Path(f"probe-{args.probe}.png")
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")
    return 0


def frames(args):
    import numpy as np
    import pyvista as pv

    pvd = Path(args.run_dir) / "frames.pvd"
    reader = pv.get_reader(str(pvd))
    times = reader.time_values
    print(f"{pvd}: {len(times)} times, t = {times[0]:.6g} .. {times[-1]:.6g} s")
    t = times[-1] if args.time is None else min(times, key=lambda x: abs(x - args.time))
    reader.set_active_time_value(t)
    blocks = reader.read()
    print(f"frame at t = {t:.6g} s:")
    # One block per data set at that time, in the order of their `part` attribute.
    for ds, mesh in zip(reader.active_datasets, blocks):
        what = {0: "fluid", 1: "walls"}.get(ds.part, f"part {ds.part}")
        if isinstance(mesh, pv.MultiBlock):  # a decomposed run's .pvtu may come back as pieces
            mesh = mesh.combine()
        print(f"  part {ds.part} ({what}, {ds.path}): {mesh.n_points} particles")
        for name in mesh.point_data.keys():
            a = np.asarray(mesh.point_data[name])
            comps = 1 if a.ndim == 1 else a.shape[1]
            mag = a if a.ndim == 1 else np.linalg.norm(a, axis=1)
            rng = f"{mag.min():.4g} .. {mag.max():.4g}" if a.size else "empty"
            print(f"    {name:<10} {str(a.dtype):<8} {comps} comp.  {'|x| ' if comps > 1 else ''}{rng}")
        if mesh.n_points:
            lo, hi = mesh.points.min(axis=0), mesh.points.max(axis=0)
            print(f"    bounds     x {lo[0]:.4g}..{hi[0]:.4g}  y {lo[1]:.4g}..{hi[1]:.4g}  z {lo[2]:.4g}..{hi[2]:.4g} m")
    return 0


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("results", help="per-point medians of a results.parquet (polars and pandas)")
    r.add_argument("parquet")
    r.set_defaults(func=results)
    q = sub.add_parser("probes", help="list a run's probes; plot one against time")
    q.add_argument("run_dir")
    q.add_argument("--probe", help="the column to plot (default: list them only)")
    q.add_argument("--out", help="PNG to write (default ./probe-NAME.png)")
    q.set_defaults(func=probes)
    f = sub.add_parser("frames", help="particle count and fields of a run's last frame (pyvista)")
    f.add_argument("run_dir")
    f.add_argument("--time", type=float, help="the frame nearest this time instead of the last")
    f.set_defaults(func=frames)
    args = p.parse_args()
    try:
        code = args.func(args)
    except BrokenPipeError:  # output cut short, e.g. by `| head`
        code = 0
    sys.exit(code)


if __name__ == "__main__":
    main()
