//! The frames, read back by VTK readers that are not ours (sph writes its VTU files itself: raw
//! appended arrays in zlib blocks). Python's meshio (what ParaView users script with) reads the
//! files `frames.pvd` lists: point and cell counts, field names and shapes, the ids, the boundary
//! beside every frame, and the collection's times. VTK itself (the `vtk` wheel: ParaView's own
//! XML readers) reads a one-rank frame, the walls, and a four-rank run's `.pvtu` indexes with
//! their pieces, and must find what sph's reader finds.
//!
//! Needs a Python with meshio and one with vtk: `SPH_VTK_PYTHON`, else `.ci-venv/bin/python` (CI
//! installs both there), else `python3`. Without one a test is reported as ignored, with the
//! reason, unless `SPH_REQUIRE_VTK_READER` is set (CI sets it), which makes a missing reader a
//! failure.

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

/// Reads each VTU or PVTU file named on the command line with VTK's XML readers; prints one JSON
/// object per file (what VTK reported as errors included).
const VTK_READER: &str = r#"
import json, sys
import vtk
from vtk.util.numpy_support import vtk_to_numpy

class Errors:
    def __init__(self):
        self.seen = []
    def __call__(self, caller, event):
        self.seen.append(event)

out = {}
for path in sys.argv[1:]:
    r = vtk.vtkXMLPUnstructuredGridReader() if path.endswith(".pvtu") else vtk.vtkXMLUnstructuredGridReader()
    errors = Errors()
    r.AddObserver("ErrorEvent", errors)
    r.SetFileName(path)
    r.Update()
    o = r.GetOutput()
    pd = o.GetPointData()
    arrays = [[pd.GetArrayName(i), pd.GetArray(i).GetNumberOfTuples(), pd.GetArray(i).GetNumberOfComponents(),
               pd.GetArray(i).GetDataTypeAsString()] for i in range(pd.GetNumberOfArrays())]
    ids = pd.GetArray("id")
    points = o.GetPoints()
    out[path] = {
        "errors": len(errors.seen),
        "points": int(o.GetNumberOfPoints()),
        "cells": int(o.GetNumberOfCells()),
        "vertices": all(o.GetCellType(c) == vtk.VTK_VERTEX for c in range(o.GetNumberOfCells())),
        "arrays": arrays,
        "id_sum": None if ids is None else int(vtk_to_numpy(ids).astype("int64").sum()),
        "coordinate_sum": 0.0 if points is None else float(vtk_to_numpy(points.GetData()).astype("float64").sum()),
    }
print(json.dumps(out))
"#;

/// The first Python that imports `module`.
fn python(module: &str) -> Option<PathBuf> {
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join(".ci-venv/bin/python");
    let candidates = std::env::var_os("SPH_VTK_PYTHON").map(PathBuf::from).into_iter().chain([venv, "python3".into()]);
    candidates
        .into_iter()
        .find(|p| Command::new(p).args(["-c", &format!("import {module}")]).output().is_ok_and(|o| o.status.success()))
}

/// `sph run experiments/scenes/dam-break.kdl` on the CPU until `until` into `dir`.
fn run_dam_break(dir: &Path, until: &str) {
    let scene_file = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/scenes/dam-break.kdl");
    let run = Command::new(env!("CARGO_BIN_EXE_sph"))
        .arg("run")
        .arg(&scene_file)
        .args(["--backend", "cpu", "--until", until, "--quiet", "--out"])
        .arg(dir)
        .output()
        .expect("run sph");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}

fn the_frames_and_pieces_read_back_in_vtk(python: &Path) {
    let root = tempfile::tempdir().expect("tempdir");
    let one = root.path().join("one");
    run_dam_break(&one, "0.011");
    // Four ranks (threads of this process), each writing its piece of every frame and of the walls.
    let four = root.path().join("four");
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/scenes/dam-break.kdl"))
        .expect("the scene");
    let scene_file = root.path().join("dam-break-grid.kdl");
    std::fs::write(&scene_file, format!("{text}\ndecomposition \"grid\" {{ ranks 2 1 2 }}\n")).expect("write");
    let scene = sph::scene::load(&scene_file, &[]).expect("the decomposed scene");
    let opts = sph::run::RunOptions {
        steps: Some(2),
        ..sph::run::RunOptions::new(sph::backend::BackendChoice::Cpu, four.clone())
    };
    sph::comm::threads::run(4, |comm| sph::run::run(&scene, &opts, comm).expect("the four-rank run").particles);
    let files = [
        one.join("frame_00001.vtu"),
        one.join("boundary.vtu"),
        four.join("frame_00000.pvtu"),
        four.join("boundary.pvtu"),
    ];
    let read = Command::new(python).args(["-c", VTK_READER]).args(&files).output().expect("run python");
    assert!(read.status.success(), "VTK could not read the frames:\n{}", String::from_utf8_lossy(&read.stderr));
    let found: serde_json::Value = serde_json::from_slice(&read.stdout).expect("the reader's JSON");
    for file in &files {
        let vtk = &found[file.to_str().unwrap()];
        let ours = sph::io::vtu::read(file).unwrap_or_else(|e| panic!("{e}"));
        let n = ours.points.len();
        assert!(n > 0, "{}: particles", file.display());
        assert_eq!(vtk["errors"], 0, "{}: {vtk}", file.display());
        assert_eq!(
            (&vtk["points"], &vtk["cells"], &vtk["vertices"]),
            (&n.into(), &n.into(), &true.into()),
            "{}",
            file.display()
        );
        let arrays: Vec<serde_json::Value> = ours
            .arrays
            .iter()
            .map(|a| {
                let kind = match a.values {
                    sph::io::vtu::Values::F32(_) => "float",
                    sph::io::vtu::Values::U32(_) => "unsigned int",
                };
                serde_json::json!([a.name, n, a.components, kind])
            })
            .collect();
        assert_eq!(vtk["arrays"], serde_json::Value::from(arrays), "{}", file.display());
        let id_sum = ours.u32("id").map(|ids| ids.iter().map(|&i| i as i64).sum::<i64>());
        assert_eq!(vtk["id_sum"], serde_json::json!(id_sum), "{}", file.display());
        let sum: f64 = ours.points.iter().flatten().map(|&c| c as f64).sum();
        let theirs = vtk["coordinate_sum"].as_f64().unwrap();
        // The same float32 coordinates summed in float64 in another order.
        assert!(
            (theirs - sum).abs() <= 1e-9 * sum.abs().max(1.0),
            "{}: coordinates sum {theirs} vs {sum}",
            file.display()
        );
    }
    let fluid = sph::scene::geometry::count_fluid(&scene) as i64;
    assert_eq!(
        found[files[2].to_str().unwrap()]["id_sum"],
        fluid * (fluid - 1) / 2,
        "every id once over the four pieces"
    );
    println!("VTK ({}) read {} files as sph's reader does", python.display(), files.len());
}

fn the_frames_read_back_in_meshio(python: &Path) {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene_file = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/scenes/dam-break.kdl");
    run_dam_break(dir.path(), "0.021");
    let read = Command::new(python).args(["-c", READER]).arg(dir.path()).output().expect("run python");
    assert!(read.status.success(), "meshio could not read the frames:\n{}", String::from_utf8_lossy(&read.stderr));
    let datasets: Vec<serde_json::Value> = serde_json::from_slice(&read.stdout).expect("the reader's JSON");

    // The layout ParaView's reader is given: raw appended arrays in zlib blocks.
    let head = std::fs::read(dir.path().join("frame_00001.vtu")).expect("a frame");
    let head = String::from_utf8_lossy(&head[..2048.min(head.len())]);
    assert!(
        head.contains("compressor=\"vtkZLibDataCompressor\"") && head.contains("<AppendedData encoding=\"raw\">"),
        "{head}"
    );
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

/// A reader's Python module, its test's name and the test.
type Reader = (&'static str, &'static str, fn(&Path));

fn main() {
    let args = libtest_mimic::Arguments::from_args();
    let required = std::env::var_os("SPH_REQUIRE_VTK_READER").is_some();
    let mut trials = Vec::new();
    let readers: [Reader; 2] = [
        ("meshio", "the_frames_read_back_in_meshio", the_frames_read_back_in_meshio),
        ("vtk", "the_frames_and_pieces_read_back_in_vtk", the_frames_and_pieces_read_back_in_vtk),
    ];
    for (module, name, test) in readers {
        let python = python(module);
        if python.is_none() {
            if required {
                panic!("SPH_REQUIRE_VTK_READER is set but no Python with {module} was found (SPH_VTK_PYTHON, .ci-venv, python3)");
            }
            eprintln!("vtk_reader: {name} ignored: no Python with {module}; set SPH_REQUIRE_VTK_READER=1 to make this a failure");
        }
        let missing = python.is_none();
        let trial = libtest_mimic::Trial::test(name, move || {
            test(&python.expect("ignored without the reader"));
            Ok(())
        });
        trials.push(trial.with_ignored_flag(missing));
    }
    libtest_mimic::run(&args, trials).exit();
}
