//! A frame as sph wrote it before it wrote its own VTU files: through vtkio 0.7, every array
//! inline (base64), zlib blocks of the given level (0: uncompressed). The unit tests read such
//! frames back (earlier runs' frames); benches/frames.rs measures the writers against each other.

use std::path::Path;

use vtkio::model::{
    Attribute, Attributes, ByteOrder, CellType, Cells, DataSet, UnstructuredGridPiece, Version, VertexNumbers, Vtk,
};

use crate::backend::Snapshot;
use crate::scene::Field;

/// Writes the fluid of `snapshot` with `fields` at `path` as vtkio does.
pub fn write(path: &Path, snapshot: &Snapshot, fields: &[Field], level: u32) {
    let n = snapshot.position.len();
    let point = fields
        .iter()
        .map(|field| match field {
            Field::Velocity => Attribute::vectors("velocity")
                .with_data(snapshot.velocity.iter().flatten().copied().collect::<Vec<f32>>()),
            Field::Density => Attribute::scalars("density", 1).with_data(snapshot.density.clone()),
            Field::Pressure => Attribute::scalars("pressure", 1).with_data(snapshot.pressure.clone()),
            Field::Id => Attribute::scalars("id", 1).with_data(snapshot.id.clone()),
            Field::Neighbours => Attribute::scalars("neighbours", 1).with_data(snapshot.neighbours.clone()),
        })
        .collect();
    let vtk = Vtk {
        version: Version::new_xml(1, 0),
        byte_order: ByteOrder::LittleEndian,
        title: "sph fluid particles".into(),
        file_path: None,
        data: DataSet::inline(UnstructuredGridPiece {
            points: snapshot.position.iter().flatten().copied().collect::<Vec<f32>>().into(),
            cells: Cells {
                cell_verts: VertexNumbers::XML {
                    connectivity: (0..n as u64).collect(),
                    offsets: (1..=n as u64).collect(),
                },
                types: vec![CellType::Vertex; n],
            },
            data: Attributes { point, cell: Vec::new() },
        }),
    };
    let xml = vtk.try_into_xml_format(vtkio::xml::Compressor::ZLib, level).expect("vtkio's model");
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).expect("create the frame"));
    xml.write(&mut out).expect("vtkio writes");
}
