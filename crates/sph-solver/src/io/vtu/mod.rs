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
//! The data arrays are appended raw binary, zlib-compressed in blocks (VTK's
//! `vtkZLibDataCompressor` layout: a UInt64 header of block count, block size, last block size
//! and each block's compressed size, then the zlib streams), the blocks compressed in parallel.
//! Written here, not by vtkio: vtkio 0.7.0-rc2 writes arrays inline only (base64 of the
//! compressed blocks, a third larger), and has no writer nor reader for raw appended data
//! (`Encoding::Raw` is behind a feature the crate does not declare). reports/vtu-frames measures
//! the two. `read` reads both layouts back.

mod read;

pub use read::{read, Frame, PointArray, ReadError, Values};

use std::borrow::Cow;
use std::io::Write;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::{atomic, OutputError};
use crate::backend::Snapshot;
use crate::scene::Field;

/// zlib level of the data arrays: 1, the fastest (frame writes stay cheap beside the steps).
const ZLIB_LEVEL: u32 = 1;

/// The uncompressed size of a compressed block \[bytes\]: each block is compressed on its own
/// thread; ParaView and meshio read any block size (VTK's own writer uses 32 KiB).
const BLOCK: usize = 1 << 20;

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
            super::remove_entry(&path).map_err(|source| OutputError::Io { path, source })?;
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

/// The name, VTK array type and component count of a point field.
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
    write_vtu(&path, position, Vec::new())?;
    Ok(path)
}

/// Writes one rank's share `position` of the boundary particles as `dir/boundary/piece_RRRR.vtu`.
pub fn write_boundary_piece(dir: &Path, rank: usize, position: &[[f32; 3]]) -> Result<PathBuf, OutputError> {
    let path = dir.join(boundary_piece_name(rank));
    if let Some(folder) = path.parent() {
        super::create_dir(folder)?;
    }
    write_vtu(&path, position, Vec::new())?;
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
    write_vtu(path, &snapshot.position, fluid_fields(snapshot, fields))
}

/// A data array of a VTU file: its attributes and its bytes (in this machine's byte order).
struct Array<'a> {
    /// `Name` (the points' array has none).
    name: Option<&'static str>,
    kind: &'static str,
    components: u32,
    bytes: Cow<'a, [u8]>,
}

/// The requested point fields of `snapshot`.
fn fluid_fields<'a>(snapshot: &'a Snapshot, fields: &[Field]) -> Vec<Array<'a>> {
    fields
        .iter()
        .map(|&field| {
            let (name, kind, components) = field_format(field);
            let bytes: &[u8] = match field {
                Field::Velocity => bytemuck::cast_slice(&snapshot.velocity),
                Field::Density => bytemuck::cast_slice(&snapshot.density),
                Field::Pressure => bytemuck::cast_slice(&snapshot.pressure),
                Field::Id => bytemuck::cast_slice(&snapshot.id),
                Field::Neighbours => bytemuck::cast_slice(&snapshot.neighbours),
            };
            Array { name: Some(name), kind, components, bytes: Cow::Borrowed(bytes) }
        })
        .collect()
}

/// The cells of `n` particles: a vertex each (what ParaView's Surface representation draws).
fn vertex_cells(n: usize) -> [Array<'static>; 3] {
    let (kind, connectivity, offsets): (_, Vec<u8>, Vec<u8>) = if i32::try_from(n + 1).is_ok() {
        let ids = |from: i32| (from..from + n as i32).flat_map(i32::to_ne_bytes).collect();
        ("Int32", ids(0), ids(1))
    } else {
        let ids = |from: i64| (from..from + n as i64).flat_map(i64::to_ne_bytes).collect();
        ("Int64", ids(0), ids(1))
    };
    /// VTK_VERTEX.
    const VERTEX: u8 = 1;
    [
        Array { name: Some("connectivity"), kind, components: 1, bytes: Cow::Owned(connectivity) },
        Array { name: Some("offsets"), kind, components: 1, bytes: Cow::Owned(offsets) },
        Array { name: Some("types"), kind: "UInt8", components: 1, bytes: Cow::Owned(vec![VERTEX; n]) },
    ]
}

/// `bytes` in VTK's compressed layout: the header (block count, block size, the last block's
/// size when it is partial, else 0, each block's compressed size; UInt64 each), then each block
/// as a zlib stream. The blocks are compressed in parallel.
fn compress(bytes: &[u8]) -> std::io::Result<Vec<u8>> {
    let blocks: Vec<Vec<u8>> = bytes
        .par_chunks(BLOCK)
        .map(|block| {
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(ZLIB_LEVEL));
            z.write_all(block)?;
            z.finish()
        })
        .collect::<std::io::Result<_>>()?;
    let header = [blocks.len(), BLOCK, bytes.len() % BLOCK].into_iter().chain(blocks.iter().map(Vec::len));
    let mut out: Vec<u8> = header.flat_map(|v| (v as u64).to_ne_bytes()).collect();
    out.reserve(blocks.iter().map(Vec::len).sum());
    blocks.iter().for_each(|b| out.extend_from_slice(b));
    Ok(out)
}

/// The byte order this machine writes (the files say which).
const BYTE_ORDER: &str = if cfg!(target_endian = "little") { "LittleEndian" } else { "BigEndian" };

/// Writes `position` as vertices with `point_data`: an XML header naming each array's offset in
/// the appended data, then the compressed arrays.
fn write_vtu(path: &Path, position: &[[f32; 3]], point_data: Vec<Array>) -> Result<(), OutputError> {
    let error = |e: &dyn std::fmt::Display| OutputError::Vtk { path: path.to_path_buf(), message: e.to_string() };
    let n = position.len();
    let points =
        Array { name: None, kind: "Float32", components: 3, bytes: Cow::Borrowed(bytemuck::cast_slice(position)) };
    let cells = vertex_cells(n);
    let sections: [(&str, Vec<&Array>); 3] =
        [("PointData", point_data.iter().collect()), ("Points", vec![&points]), ("Cells", cells.iter().collect())];
    let arrays: Vec<&Array> = sections.iter().flat_map(|(_, a)| a.iter().copied()).collect();
    let data: Vec<Vec<u8>> =
        arrays.iter().map(|a| compress(&a.bytes)).collect::<Result<_, _>>().map_err(|e| error(&e))?;
    let mut text = format!(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"{BYTE_ORDER}\" \
         header_type=\"UInt64\" compressor=\"vtkZLibDataCompressor\">\n  <UnstructuredGrid>\n    \
         <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n"
    );
    let mut offsets = data.iter().scan(0, |at, d| Some(std::mem::replace(at, *at + d.len())));
    for (section, list) in &sections {
        text.push_str(&format!("      <{section}>\n"));
        for array in list {
            let name = array.name.map(|n| format!(" Name=\"{n}\"")).unwrap_or_default();
            // One component is VTK's default (and readers then give a flat array).
            let components = match array.components {
                1 => String::new(),
                c => format!(" NumberOfComponents=\"{c}\""),
            };
            let offset = offsets.next().expect("an offset per array");
            text.push_str(&format!(
                "        <DataArray type=\"{}\"{name}{components} format=\"appended\" offset=\"{offset}\"/>\n",
                array.kind
            ));
        }
        text.push_str(&format!("      </{section}>\n"));
    }
    text.push_str("    </Piece>\n  </UnstructuredGrid>\n  <AppendedData encoding=\"raw\">\n    _");
    atomic::write_with(path, |out| {
        out.write_all(text.as_bytes())?;
        data.iter().try_for_each(|d| out.write_all(d))?;
        // A line break after the data: readers (meshio) cut the data at the last one before the end tag.
        out.write_all(b"\n  </AppendedData>\n</VTKFile>\n")
    })
    .map_err(|e| error(&e))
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

/// The frames as sph wrote them before, through vtkio (shared with benches/frames.rs).
#[cfg(test)]
mod vtkio_frame;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::BackendChoice;
    use crate::physics::timestep::StepRule;

    /// The dam break's fluid after `steps` CPU steps (a frame with the flow under way).
    fn dam_break_after(steps: usize) -> (Snapshot, Vec<Field>) {
        let scene = crate::scene::load(
            Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../experiments/scenes/dam-break.kdl")),
            &[],
        )
        .expect("scene");
        let (mut backend, _) = crate::backend::create(&scene, BackendChoice::Cpu).expect("CPU backend");
        let rule = StepRule::new(&scene);
        let mut report = backend.report();
        for _ in 0..steps {
            report = backend.step(rule.dt(report.max_speed, report.max_accel)).expect("a step");
        }
        (backend.snapshot(), scene.output.fields.clone())
    }

    /// Checks that `frame` holds exactly `snapshot`'s particles and the requested fields.
    fn assert_same(frame: &Frame, snapshot: &Snapshot, fields: &[Field]) {
        assert_eq!(frame.points, snapshot.position);
        let names: Vec<&str> = fields.iter().map(|f| field_format(*f).0).collect();
        assert_eq!(frame.names(), names);
        for field in fields {
            let name = field_format(*field).0;
            match field {
                Field::Velocity => {
                    assert_eq!(
                        frame.f32(name).expect(name),
                        snapshot.velocity.iter().flatten().copied().collect::<Vec<_>>()
                    )
                }
                Field::Density => assert_eq!(frame.f32(name).expect(name), snapshot.density),
                Field::Pressure => assert_eq!(frame.f32(name).expect(name), snapshot.pressure),
                Field::Id => assert_eq!(frame.u32(name).expect(name), snapshot.id),
                Field::Neighbours => assert_eq!(frame.u32(name).expect(name), snapshot.neighbours),
            }
        }
    }

    #[test]
    fn frames_read_back_exactly_and_are_smaller_than_vtkios() {
        let (snapshot, mut fields) = dam_break_after(300);
        fields.push(Field::Neighbours);
        let n = snapshot.position.len();
        let dir = tempfile::tempdir().expect("tempdir");
        let bytes = |path: &Path| std::fs::metadata(path).expect("written").len() as f64 / n as f64;
        let ours = dir.path().join("appended.vtu");
        write_fluid(&ours, &snapshot, &fields).expect("write");
        assert_same(&read(&ours).expect("read"), &snapshot, &fields);
        // The frames of earlier runs: vtkio's inline arrays, compressed and not, read the same.
        let (inline_zlib, inline_plain) = (dir.path().join("inline-zlib.vtu"), dir.path().join("inline.vtu"));
        vtkio_frame::write(&inline_zlib, &snapshot, &fields, ZLIB_LEVEL);
        vtkio_frame::write(&inline_plain, &snapshot, &fields, 0);
        assert_same(&read(&inline_zlib).expect("read vtkio's zlib frame"), &snapshot, &fields);
        assert_same(&read(&inline_plain).expect("read vtkio's plain frame"), &snapshot, &fields);
        let (a, z, p) = (bytes(&ours), bytes(&inline_zlib), bytes(&inline_plain));
        eprintln!(
            "dam break, {n} particles: {a:.1} B/particle appended raw zlib, {z:.1} vtkio inline zlib, {p:.1} inline"
        );
        // The same zlib level on both: raw bytes are 3/4 of their base64, less the XML around
        // them (measured: 44.2, 55.3 and 76.4 B/particle, 0.80 of vtkio's zlib frame).
        assert!(a < 0.85 * z && z < p, "{a:.1}, {z:.1}, {p:.1} bytes per particle");
    }

    #[test]
    fn an_empty_piece_and_a_boundary_read_back() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = write_boundary_piece(dir.path(), 3, &[]).expect("an empty piece");
        assert_eq!(read(&path).expect("read"), Frame::default());
        let wall: Vec<[f32; 3]> = (0..5000).map(|i| [i as f32, -1.0, 0.5 * i as f32]).collect();
        let path = write_boundary(dir.path(), &wall).expect("the boundary");
        assert_eq!(read(&path).expect("read").points, wall);
    }

    #[test]
    fn a_damaged_frame_is_an_error_that_names_it() {
        let (snapshot, fields) = dam_break_after(0);
        let dir = tempfile::tempdir().expect("tempdir");
        let path = write_frame(dir.path(), 0, &snapshot, &fields).expect("write");
        let good = std::fs::read(&path).expect("read");
        let damaged = dir.path().join("damaged.vtu");
        let data = good.windows(1).position(|w| w == b"_").expect("the data marker") + 1;
        // Cut anywhere in the data: an error. A flipped bit in a block count or a size: an error
        // or, where zlib's own stream end makes the size moot, the same frame; never a panic, an
        // abort or a frame of other particles.
        let original = read(&path).expect("the frame");
        for k in 1..40 {
            std::fs::write(&damaged, &good[..data + (good.len() - data) * k / 40]).expect("write");
            let e = read(&damaged).expect_err(&format!("a frame cut at {k}/40 of its data read"));
            assert_eq!(e.path, damaged, "{e}");
        }
        let mut errors = 0;
        for at in [data, data + 3, data + 7, data + 8, data + 16, data + 8 * 3, data + 8 * 3 + 5] {
            let mut flipped = good.clone();
            flipped[at] ^= 0x40;
            std::fs::write(&damaged, &flipped).expect("write");
            match read(&damaged) {
                Err(e) => {
                    assert_eq!(e.path, damaged, "{e}");
                    errors += 1;
                }
                Ok(frame) => assert_eq!(frame, original, "byte {} flipped read as other particles", at - data),
            }
        }
        assert!(errors >= 4, "{errors} of 7 flips found");
    }
}
