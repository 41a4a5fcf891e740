//! ParaView frames: one VTU (XML unstructured grid, binary data arrays) per output time, plus a
//! `frames.pvd` collection that gives each frame its simulated time. A decomposed run writes
//! each rank's particles as its own piece (`frame_NNNNN/piece_RRRR.vtu`, written by that rank)
//! and a `frame_NNNNN.pvtu` index of the pieces (ParaView's parallel format), so no host ever
//! holds the whole state. vtkio reads the parallel formats but does not write them, so the
//! index (a few lines of XML, like the `.pvd`) is written here.

use std::path::{Path, PathBuf};

use vtkio::model::{
    Attribute, Attributes, ByteOrder, CellType, Cells, DataSet, UnstructuredGridPiece, Version, VertexNumbers, Vtk,
};

use super::OutputError;
use crate::backend::Snapshot;
use crate::scene::Field;

/// The path of frame `index`: `dir/frame_NNNNN.vtu`.
pub fn frame_path(dir: &Path, index: usize) -> PathBuf {
    dir.join(format!("frame_{index:05}.vtu"))
}

/// The index of the pieces of frame `index`: `dir/frame_NNNNN.pvtu`.
pub fn parallel_frame_path(dir: &Path, index: usize) -> PathBuf {
    dir.join(format!("frame_{index:05}.pvtu"))
}

/// The piece of `rank` in frame `index`, relative to `dir` (as the index names it).
fn piece_name(index: usize, rank: usize) -> String {
    format!("frame_{index:05}/piece_{rank:04}.vtu")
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
    write_vtu(&path, snapshot, fields)?;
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
    write_vtu(&path, snapshot, fields)?;
    Ok(path)
}

/// Writes `parallel_frame_path(dir, index)`: the pieces of `ranks` ranks with the point fields.
pub fn write_parallel_frame(dir: &Path, index: usize, ranks: usize, fields: &[Field]) -> Result<PathBuf, OutputError> {
    let path = parallel_frame_path(dir, index);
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
    for rank in 0..ranks {
        text.push_str(&format!("    <Piece Source=\"{}\"/>\n", piece_name(index, rank)));
    }
    text.push_str("  </PUnstructuredGrid>\n</VTKFile>\n");
    std::fs::write(&path, text).map_err(|source| OutputError::Io { path: path.clone(), source })?;
    Ok(path)
}

fn write_vtu(path: &Path, snapshot: &Snapshot, fields: &[Field]) -> Result<(), OutputError> {
    let n = snapshot.position.len();
    let points: Vec<f32> = snapshot.position.iter().flatten().copied().collect();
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
    let vtk = Vtk {
        version: Version::new_xml(1, 0),
        byte_order: ByteOrder::LittleEndian,
        title: String::from("sph fluid particles"),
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
    };
    vtk.export(path).map_err(|e| OutputError::Vtk { path: path.to_path_buf(), message: e.to_string() })
}

/// Writes `dir/frames.pvd` listing (time, file) of every frame so far.
pub fn write_collection(dir: &Path, frames: &[(f64, PathBuf)]) -> Result<(), OutputError> {
    let path = dir.join("frames.pvd");
    let mut text =
        String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n  <Collection>\n");
    for (t, file) in frames {
        let name = file.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
        text.push_str(&format!("    <DataSet timestep=\"{t}\" part=\"0\" file=\"{name}\"/>\n"));
    }
    text.push_str("  </Collection>\n</VTKFile>\n");
    std::fs::write(&path, text).map_err(|source| OutputError::Io { path, source })
}
