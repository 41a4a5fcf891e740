//! ParaView frames: one VTU (XML unstructured grid, zlib-compressed binary data arrays) per
//! output time, the boundary particles once (`boundary.vtu`), and a `frames.pvd` collection that
//! gives each frame its simulated time and shows the boundary beside it at every time. A
//! decomposed run writes each rank's particles as its own piece (`frame_NNNNN/piece_RRRR.vtu`,
//! written by that rank) and a `frame_NNNNN.pvtu` index of the pieces (ParaView's parallel
//! format), so no host ever holds the whole state; the boundary likewise (`boundary/piece_RRRR.vtu`
//! and `boundary.pvtu`, each rank a share of the boundary lattice). vtkio reads the parallel
//! formats but does not write them, so the index (a few lines of XML, like the `.pvd`) is
//! written here.
//!
//! vtkio 0.7.0-rc2 writes binary arrays inline (base64 of the compressed blocks): it has no
//! writer (nor reader) for raw appended data, whose `Encoding::Raw` is behind a feature the crate
//! does not declare.

use std::path::{Path, PathBuf};

use vtkio::model::{
    Attribute, Attributes, ByteOrder, CellType, Cells, DataSet, UnstructuredGridPiece, Version, VertexNumbers, Vtk,
};
use vtkio::xml::Compressor;

use super::{atomic, OutputError};
use crate::backend::Snapshot;
use crate::scene::Field;

/// zlib level of the data arrays: 1, the fastest (frame writes stay cheap beside the steps).
const ZLIB_LEVEL: u32 = 1;

/// The boundary particles of a one-rank run.
pub const BOUNDARY_FILE: &str = "boundary.vtu";
/// The index of the boundary pieces of a decomposed run.
pub const BOUNDARY_INDEX: &str = "boundary.pvtu";

/// The path of frame `index`: `dir/frame_NNNNN.vtu`.
pub fn frame_path(dir: &Path, index: usize) -> PathBuf {
    dir.join(format!("frame_{index:05}.vtu"))
}

/// The index of the pieces of frame `index`: `dir/frame_NNNNN.pvtu`.
pub fn parallel_frame_path(dir: &Path, index: usize) -> PathBuf {
    dir.join(format!("frame_{index:05}.pvtu"))
}

/// Removes frames `first`, `first + 1`, ... (files, indexes and piece folders) until one is
/// missing: the frames of a run past the checkpoint it is resumed from.
pub fn remove_frames_from(dir: &Path, first: usize) -> Result<(), OutputError> {
    for index in first.. {
        let pieces = dir.join(format!("frame_{index:05}"));
        let found: Vec<PathBuf> = [frame_path(dir, index), parallel_frame_path(dir, index), pieces]
            .into_iter()
            .filter(|p| p.symlink_metadata().is_ok())
            .collect();
        if found.is_empty() {
            return Ok(());
        }
        for path in found {
            super::folder::remove_entry(&path).map_err(|source| OutputError::Io { path, source })?;
        }
    }
    Ok(())
}

/// The piece of `rank` in frame `index`, relative to `dir` (as the index names it).
fn piece_name(index: usize, rank: usize) -> String {
    format!("frame_{index:05}/piece_{rank:04}.vtu")
}

/// The boundary piece of `rank`, relative to `dir`.
fn boundary_piece_name(rank: usize) -> String {
    format!("boundary/piece_{rank:04}.vtu")
}

/// The VTK array type and component count of a point field (what vtkio writes for it).
fn field_format(field: Field) -> (&'static str, &'static str, u32) {
    match field {
        Field::Velocity => ("velocity", "Float32", 3),
        Field::Density => ("density", "Float32", 1),
        Field::Pressure => ("pressure", "Float32", 1),
        Field::Id => ("id", "UInt32", 1),
        Field::Neighbours => ("neighbours", "UInt32", 1),
    }
}

/// Writes `snapshot` as `frame_path(dir, index)` with the requested point fields.
pub fn write_frame(dir: &Path, index: usize, snapshot: &Snapshot, fields: &[Field]) -> Result<PathBuf, OutputError> {
    let path = frame_path(dir, index);
    write_fluid(&path, snapshot, fields)?;
    Ok(path)
}

/// Writes one rank's `snapshot` as its piece of frame `index`.
pub fn write_piece(
    dir: &Path,
    index: usize,
    rank: usize,
    snapshot: &Snapshot,
    fields: &[Field],
) -> Result<PathBuf, OutputError> {
    let path = dir.join(piece_name(index, rank));
    if let Some(folder) = path.parent() {
        super::create_dir(folder)?;
    }
    write_fluid(&path, snapshot, fields)?;
    Ok(path)
}

/// Writes the boundary particles `position` (all of them) as `dir/boundary.vtu`.
pub fn write_boundary(dir: &Path, position: &[[f32; 3]]) -> Result<PathBuf, OutputError> {
    let path = dir.join(BOUNDARY_FILE);
    write_vtu(&path, "sph boundary particles", position, Vec::new())?;
    Ok(path)
}

/// Writes one rank's share `position` of the boundary particles as `dir/boundary/piece_RRRR.vtu`.
pub fn write_boundary_piece(dir: &Path, rank: usize, position: &[[f32; 3]]) -> Result<PathBuf, OutputError> {
    let path = dir.join(boundary_piece_name(rank));
    if let Some(folder) = path.parent() {
        super::create_dir(folder)?;
    }
    write_vtu(&path, "sph boundary particles", position, Vec::new())?;
    Ok(path)
}

/// Writes `dir/boundary.pvtu`: the boundary pieces of `ranks` ranks (positions only).
pub fn write_parallel_boundary(dir: &Path, ranks: usize) -> Result<PathBuf, OutputError> {
    let path = dir.join(BOUNDARY_INDEX);
    let pieces: Vec<String> = (0..ranks).map(boundary_piece_name).collect();
    write_index(&path, &[], &pieces)?;
    Ok(path)
}

/// Writes `parallel_frame_path(dir, index)`: the pieces of `ranks` ranks with the point fields.
pub fn write_parallel_frame(dir: &Path, index: usize, ranks: usize, fields: &[Field]) -> Result<PathBuf, OutputError> {
    let path = parallel_frame_path(dir, index);
    let pieces: Vec<String> = (0..ranks).map(|rank| piece_name(index, rank)).collect();
    write_index(&path, fields, &pieces)?;
    Ok(path)
}

/// Writes a `.pvtu` index at `path` of `pieces` (relative to its folder) with the point fields.
fn write_index(path: &Path, fields: &[Field], pieces: &[String]) -> Result<(), OutputError> {
    let mut text = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"PUnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" \
         header_type=\"UInt64\">\n  <PUnstructuredGrid GhostLevel=\"0\">\n    <PPointData>\n",
    );
    for &field in fields {
        let (name, kind, components) = field_format(field);
        text.push_str(&format!(
            "      <PDataArray type=\"{kind}\" Name=\"{name}\" NumberOfComponents=\"{components}\"/>\n"
        ));
    }
    text.push_str("    </PPointData>\n    <PPoints>\n      <PDataArray type=\"Float32\" NumberOfComponents=\"3\"/>\n    </PPoints>\n");
    for piece in pieces {
        text.push_str(&format!("    <Piece Source=\"{piece}\"/>\n"));
    }
    text.push_str("  </PUnstructuredGrid>\n</VTKFile>\n");
    atomic::write(path, text).map_err(|source| OutputError::Io { path: path.to_path_buf(), source })
}

/// Writes the fluid particles of `snapshot` with the requested point fields.
fn write_fluid(path: &Path, snapshot: &Snapshot, fields: &[Field]) -> Result<(), OutputError> {
    write_vtu(path, "sph fluid particles", &snapshot.position, fluid_fields(snapshot, fields))
}

/// The requested point fields of `snapshot`.
fn fluid_fields(snapshot: &Snapshot, fields: &[Field]) -> Vec<Attribute> {
    let mut point_data = Vec::new();
    for field in fields {
        let name = field_format(*field).0;
        let attribute = match field {
            Field::Velocity => {
                Attribute::vectors(name).with_data(snapshot.velocity.iter().flatten().copied().collect::<Vec<f32>>())
            }
            Field::Density => Attribute::scalars(name, 1).with_data(snapshot.density.clone()),
            Field::Pressure => Attribute::scalars(name, 1).with_data(snapshot.pressure.clone()),
            Field::Id => Attribute::scalars(name, 1).with_data(snapshot.id.clone()),
            Field::Neighbours => Attribute::scalars(name, 1).with_data(snapshot.neighbours.clone()),
        };
        point_data.push(attribute);
    }
    point_data
}

/// Writes `position` as vertices with `point_data`, every array zlib-compressed.
fn write_vtu(path: &Path, title: &str, position: &[[f32; 3]], point_data: Vec<Attribute>) -> Result<(), OutputError> {
    let error = |e: &dyn std::fmt::Display| OutputError::Vtk { path: path.to_path_buf(), message: e.to_string() };
    let file =
        model(title, position, point_data).try_into_xml_format(Compressor::ZLib, ZLIB_LEVEL).map_err(|e| error(&e))?;
    atomic::write_with(path, |out| file.write(out).map_err(std::io::Error::other)).map_err(|e| error(&e))
}

/// The unstructured grid of `position` as vertices with `point_data`.
fn model(title: &str, position: &[[f32; 3]], point_data: Vec<Attribute>) -> Vtk {
    let n = position.len();
    let points: Vec<f32> = position.iter().flatten().copied().collect();
    Vtk {
        version: Version::new_xml(1, 0),
        byte_order: ByteOrder::LittleEndian,
        title: title.to_string(),
        file_path: None,
        data: DataSet::inline(UnstructuredGridPiece {
            points: points.into(),
            cells: Cells {
                cell_verts: VertexNumbers::XML {
                    connectivity: (0..n as u64).collect(),
                    offsets: (1..=n as u64).collect(),
                },
                types: vec![CellType::Vertex; n],
            },
            data: Attributes { point: point_data, cell: Vec::new() },
        }),
    }
}

/// Writes `dir/frames.pvd` listing (time, file) of every frame so far, as part 0 of each time,
/// and `boundary` (the boundary file, when there is one) as part 1 of every time.
pub fn write_collection(dir: &Path, frames: &[(f64, PathBuf)], boundary: Option<&Path>) -> Result<(), OutputError> {
    let path = dir.join("frames.pvd");
    let name = |file: &Path| file.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
    let mut text =
        String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n  <Collection>\n");
    for (t, file) in frames {
        text.push_str(&format!("    <DataSet timestep=\"{t}\" part=\"0\" file=\"{}\"/>\n", name(file)));
        if let Some(b) = boundary {
            text.push_str(&format!("    <DataSet timestep=\"{t}\" part=\"1\" file=\"{}\"/>\n", name(b)));
        }
    }
    text.push_str("  </Collection>\n</VTKFile>\n");
    atomic::write(&path, text).map_err(|source| OutputError::Io { path, source })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::BackendChoice;
    use crate::physics::timestep::StepRule;

    /// The dam break's fluid after `steps` CPU steps (a frame with the flow under way).
    fn dam_break_after(steps: usize) -> (Snapshot, Vec<Field>) {
        let scene = crate::scene::load(Path::new("experiments/scenes/dam-break.kdl"), &[]).expect("scene");
        let (mut backend, _) = crate::backend::create(&scene, BackendChoice::Cpu).expect("CPU backend");
        let rule = StepRule::new(&scene);
        let mut report = backend.report();
        for _ in 0..steps {
            report = backend.step(rule.dt(report.max_speed, report.max_accel)).expect("a step");
        }
        (backend.snapshot(), scene.output.fields.clone())
    }

    #[test]
    fn compressed_frames_are_smaller_and_read_back_exactly() {
        let (snapshot, fields) = dam_break_after(300);
        let n = snapshot.position.len();
        let dir = tempfile::tempdir().expect("tempdir");
        let bytes = |path: &Path| std::fs::metadata(path).expect("written").len() as f64 / n as f64;
        let compressed = dir.path().join("zlib.vtu");
        write_fluid(&compressed, &snapshot, &fields).expect("write");
        // vtkio's default: uncompressed base64 arrays inline (what sph wrote before).
        let plain = dir.path().join("plain.vtu");
        model("plain", &snapshot.position, fluid_fields(&snapshot, &fields)).export(&plain).expect("write");
        let (z, p) = (bytes(&compressed), bytes(&plain));
        eprintln!("dam break, {n} particles, fields {fields:?}: {z:.1} B/particle zlib level {ZLIB_LEVEL}, {p:.1} uncompressed");
        // Measured: 53.9 vs 71.1 (float32 fields compress little, and vtkio base64-encodes the
        // compressed blocks inline).
        assert!(z < 0.8 * p, "{z:.1} vs {p:.1} bytes per particle");

        let vtk = Vtk::import(&compressed).expect("vtkio reads it");
        let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else { panic!("an unstructured grid") };
        let piece = pieces.into_iter().next().expect("a piece").into_loaded_piece_data(None).expect("piece data");
        let points: Vec<f32> = piece.points.cast_into().expect("f32 points");
        assert_eq!(points, snapshot.position.iter().flatten().copied().collect::<Vec<f32>>());
        let density = piece.data.point.iter().find_map(|a| match a {
            Attribute::DataArray(d) if d.name == "density" => d.data.clone().cast_into::<f32>(),
            _ => None,
        });
        assert_eq!(density.expect("density"), snapshot.density);
    }
}
