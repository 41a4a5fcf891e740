//! ParaView frames: one VTU (XML unstructured grid, binary data arrays) per output time, plus a
//! `frames.pvd` collection that gives each frame its simulated time.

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

/// Writes `snapshot` as `frame_path(dir, index)` with the requested point fields.
pub fn write_frame(dir: &Path, index: usize, snapshot: &Snapshot, fields: &[Field]) -> Result<PathBuf, OutputError> {
    let path = frame_path(dir, index);
    let n = snapshot.position.len();
    let points: Vec<f32> = snapshot.position.iter().flatten().copied().collect();
    let mut point_data = Vec::new();
    for field in fields {
        let attribute = match field {
            Field::Velocity => Attribute::vectors("velocity")
                .with_data(snapshot.velocity.iter().flatten().copied().collect::<Vec<f32>>()),
            Field::Density => Attribute::scalars("density", 1).with_data(snapshot.density.clone()),
            Field::Pressure => Attribute::scalars("pressure", 1).with_data(snapshot.pressure.clone()),
            Field::Id => Attribute::scalars("id", 1).with_data(snapshot.id.clone()),
            Field::Neighbours => Attribute::scalars("neighbours", 1).with_data(snapshot.neighbours.clone()),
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
    vtk.export(&path).map_err(|e| OutputError::Vtk { path: path.clone(), message: e.to_string() })?;
    Ok(path)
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
