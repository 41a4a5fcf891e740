//! The frames, read back by a VTK reader that is not ours: Python's meshio (what ParaView users
//! script with), reading the files `frames.pvd` lists: point and cell counts, field names and
//! shapes, the ids, the boundary beside every frame, and the collection's times.
//!
//! Needs a Python with meshio: `SPH_VTK_PYTHON`, else `.ci-venv/bin/python` (CI installs meshio
//! there), else `python3`. Without one the test is reported as ignored, with the reason, unless
//! `SPH_REQUIRE_VTK_READER` is set (CI sets it), which makes a missing reader a failure.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Reads every dataset of DIR/frames.pvd with meshio; prints one JSON object per dataset.
const READER: &str = r#"
import json, os, sys
import xml.etree.ElementTree as ET
import meshio

folder = sys.argv[1]
out = []
for ds in ET.parse(os.path.join(folder, "frames.pvd")).getroot().iter("DataSet"):
    mesh = meshio.read(os.path.join(folder, ds.get("file")))
    ids = mesh.point_data.get("id")
    out.append({
        "file": ds.get("file"),
        "part": int(ds.get("part")),
        "time": float(ds.get("timestep")),
        "points": int(len(mesh.points)),
        "cells": int(sum(len(block.data) for block in mesh.cells)),
        "fields": {name: list(values.shape) for name, values in mesh.point_data.items()},
        "id_sum": None if ids is None else int(ids.astype("int64").sum()),
        "min": [float(c) for c in mesh.points.min(axis=0)],
        "max": [float(c) for c in mesh.points.max(axis=0)],
    })
print(json.dumps(out))
"#;

/// The first Python that imports meshio.
fn python() -> Option<PathBuf> {
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join(".ci-venv/bin/python");
    let candidates = std::env::var_os("SPH_VTK_PYTHON").map(PathBuf::from).into_iter().chain([venv, "python3".into()]);
    candidates
        .into_iter()
        .find(|p| Command::new(p).args(["-c", "import meshio"]).output().is_ok_and(|o| o.status.success()))
}

fn the_frames_read_back_in_meshio(python: &Path) {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene_file = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/scenes/dam-break.kdl");
    let run = Command::new(env!("CARGO_BIN_EXE_sph"))
        .arg("run")
        .arg(&scene_file)
        .args(["--backend", "cpu", "--until", "0.021", "--quiet", "--out"])
        .arg(dir.path())
        .output()
        .expect("run sph");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let read = Command::new(python).args(["-c", READER]).arg(dir.path()).output().expect("run python");
    assert!(read.status.success(), "meshio could not read the frames:\n{}", String::from_utf8_lossy(&read.stderr));
    let datasets: Vec<serde_json::Value> = serde_json::from_slice(&read.stdout).expect("the reader's JSON");

    let scene = sph::scene::load(&scene_file, &[]).expect("scene");
    let (fluid, boundary) = (sph::scene::geometry::count_fluid(&scene), sph::scene::geometry::count_boundary(&scene));
    let frames: Vec<&serde_json::Value> = datasets.iter().filter(|d| d["part"] == 0).collect();
    let walls: Vec<&serde_json::Value> = datasets.iter().filter(|d| d["part"] == 1).collect();
    let names: Vec<&str> = frames.iter().map(|d| d["file"].as_str().unwrap()).collect();
    assert_eq!(names, ["frame_00000.vtu", "frame_00001.vtu", "frame_00002.vtu"]);
    let times: Vec<f64> = frames.iter().map(|d| d["time"].as_f64().unwrap()).collect();
    assert_eq!(times[0], 0.0);
    for (k, t) in times.iter().enumerate().skip(1) {
        // Frames every 0.01 s: the first step that reaches each multiple.
        assert!((0.01 * k as f64..0.01 * k as f64 + 1e-3).contains(t), "frame {k} at t = {t}");
    }
    let n = fluid as i64;
    for f in &frames {
        assert_eq!(f["points"], fluid, "{f}");
        assert_eq!(f["cells"], fluid, "one vertex cell per particle: {f}");
        let fields = serde_json::json!({"velocity": [n, 3], "density": [n], "pressure": [n], "id": [n]});
        assert_eq!(f["fields"], fields, "{f}");
        assert_eq!(f["id_sum"], n * (n - 1) / 2, "every id once: {f}");
    }
    // The column starts within [0, a]^2 in x and z.
    assert!(frames[0]["max"][0].as_f64().unwrap() <= 0.05715 && frames[0]["min"][2].as_f64().unwrap() >= 0.0);
    assert_eq!(walls.len(), frames.len(), "the walls beside every frame");
    for (w, f) in walls.iter().zip(&frames) {
        assert_eq!((w["file"].as_str(), &w["time"]), (Some("boundary.vtu"), &f["time"]), "{w}");
        assert_eq!(w["points"], boundary, "{w}");
        assert_eq!(w["fields"], serde_json::json!({}), "{w}");
    }
    // The floor's layers lie below the fluid.
    assert!(walls[0]["min"][2].as_f64().unwrap() < 0.0, "{}", walls[0]);
    println!(
        "meshio ({}) read {} datasets: {fluid} fluid, {boundary} boundary particles",
        python.display(),
        datasets.len()
    );
}

fn main() {
    let args = libtest_mimic::Arguments::from_args();
    let python = python();
    if python.is_none() {
        if std::env::var_os("SPH_REQUIRE_VTK_READER").is_some() {
            panic!(
                "SPH_REQUIRE_VTK_READER is set but no Python with meshio was found (SPH_VTK_PYTHON, .ci-venv, python3)"
            );
        }
        eprintln!("vtk_reader: ignored: no Python with meshio; set SPH_REQUIRE_VTK_READER=1 to make this a failure");
    }
    let missing = python.is_none();
    let trial = libtest_mimic::Trial::test("the_frames_read_back_in_meshio", move || {
        the_frames_read_back_in_meshio(&python.expect("ignored without meshio"));
        Ok(())
    })
    .with_ignored_flag(missing);
    libtest_mimic::run(&args, vec![trial]).exit();
}
