//! VTK XML output that ParaView opens: an unstructured grid of points joined by line cells, with named
//! `f64` point and cell arrays (`.vtu`, written and read by the vtkio crate), and a `.pvd` collection that
//! lists several such files as the steps of one data set.
//!
//! The arrays are stored in vtkio's binary (base64) encoding, so every `f64` reads back bit for bit. The
//! `.pvd` file is a six-line XML index that vtkio has no type for; it is written here (names escaped).

use std::fmt::Write as _;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use vtkio::model::{
    Attribute, Attributes, ByteOrder, CellType, Cells, DataSet, IOBuffer, UnstructuredGridPiece,
    Version, VertexNumbers, Vtk,
};

/// Why a VTK file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum VtkError {
    #[error("{path}: cannot create the VTK output directory: {source}")]
    Directory {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
}

/// A named array of `components` values per point or per cell, component-fastest.
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    pub name: String,
    pub components: usize,
    pub values: Vec<f64>,
}

impl Array {
    /// A scalar array.
    pub fn scalars(name: impl Into<String>, values: Vec<f64>) -> Self {
        Self {
            name: name.into(),
            components: 1,
            values,
        }
    }

    /// A 3-vector array from its vectors.
    pub fn vectors(name: impl Into<String>, values: impl IntoIterator<Item = [f64; 3]>) -> Self {
        Self {
            name: name.into(),
            components: 3,
            values: values.into_iter().flatten().collect(),
        }
    }
}

/// Points, line cells between pairs of them, and their arrays.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Grid {
    pub points: Vec<[f64; 3]>,
    pub lines: Vec<[usize; 2]>,
    pub point_data: Vec<Array>,
    pub cell_data: Vec<Array>,
}

impl Grid {
    /// The point array of this name.
    pub fn point_array(&self, name: &str) -> Option<&Array> {
        self.point_data.iter().find(|a| a.name == name)
    }

    /// The cell array of this name.
    pub fn cell_array(&self, name: &str) -> Option<&Array> {
        self.cell_data.iter().find(|a| a.name == name)
    }

    /// Why the grid cannot be written as it is (a line to a missing point, an array of the wrong length).
    fn inconsistency(&self) -> Option<String> {
        let n = self.points.len();
        if let Some((i, l)) = self
            .lines
            .iter()
            .enumerate()
            .find(|(_, l)| l[0].max(l[1]) >= n)
        {
            return Some(format!("line {i} joins {l:?}, but there are {n} points"));
        }
        let check = |arrays: &[Array], count: usize, of: &str| {
            arrays.iter().find_map(|a| {
                (a.components == 0 || a.values.len() != a.components * count).then(|| {
                    format!(
                        "{of} array `{}` has {} values, not {} × {count} {of}s",
                        a.name,
                        a.values.len(),
                        a.components
                    )
                })
            })
        };
        check(&self.point_data, n, "point")
            .or_else(|| check(&self.cell_data, self.lines.len(), "cell"))
    }
}

fn attributes(arrays: &[Array]) -> Vec<Attribute> {
    arrays
        .iter()
        .map(|a| {
            Attribute::generic(a.name.clone(), a.components as u32).with_data(a.values.clone())
        })
        .collect()
}

/// The `.vtu` text of a grid.
pub fn to_vtu(grid: &Grid) -> Result<Vec<u8>, String> {
    if let Some(why) = grid.inconsistency() {
        return Err(why);
    }
    let piece = UnstructuredGridPiece {
        points: IOBuffer::F64(grid.points.iter().flatten().copied().collect()),
        cells: Cells {
            cell_verts: VertexNumbers::XML {
                connectivity: grid.lines.iter().flatten().map(|&i| i as u64).collect(),
                offsets: (1..=grid.lines.len() as u64).map(|k| 2 * k).collect(),
            },
            types: vec![CellType::Line; grid.lines.len()],
        },
        data: Attributes {
            point: attributes(&grid.point_data),
            cell: attributes(&grid.cell_data),
        },
    };
    let vtk = Vtk {
        version: Version::new_xml(1, 0),
        title: String::new(),
        // The byte order of every machine ParaView runs on: no swapping when it reads.
        byte_order: ByteOrder::LittleEndian,
        data: DataSet::inline(piece),
        file_path: None,
    };
    let mut bytes = Vec::new();
    vtk.write_xml(&mut bytes).map_err(|e| e.to_string())?;
    Ok(bytes)
}

/// Writes a grid to `path` (a `.vtu` file) atomically.
pub fn write_grid(path: &Path, grid: &Grid) -> Result<(), VtkError> {
    let bytes = to_vtu(grid).map_err(|message| VtkError::Format {
        path: path.to_path_buf(),
        message,
    })?;
    crate::io::atomic::write_atomic(path, &bytes).map_err(|source| VtkError::Write {
        path: path.to_path_buf(),
        source,
    })
}

fn arrays(attributes: Vec<Attribute>, path: &Path) -> Result<Vec<Array>, VtkError> {
    attributes
        .into_iter()
        .map(|a| match a {
            Attribute::DataArray(d) => Ok(Array {
                components: d.elem.num_comp() as usize,
                values: d.data.cast_into::<f64>().ok_or_else(|| VtkError::Format {
                    path: path.to_path_buf(),
                    message: format!("array `{}` is not numeric", d.name),
                })?,
                name: d.name,
            }),
            Attribute::Field { name, .. } => Err(VtkError::Format {
                path: path.to_path_buf(),
                message: format!("field attribute `{name}` is not a data array"),
            }),
        })
        .collect()
}

/// Reads a `.vtu` file of line cells (what [`write_grid`] writes).
pub fn read_grid(path: &Path) -> Result<Grid, VtkError> {
    let format = |message: String| VtkError::Format {
        path: path.to_path_buf(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|source| VtkError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let vtk = Vtk::parse_xml(Cursor::new(bytes)).map_err(|e| format(e.to_string()))?;
    let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
        return Err(format("not an unstructured grid".into()));
    };
    let [piece] = &pieces[..] else {
        return Err(format(format!("{} pieces, expected 1", pieces.len())));
    };
    let piece = piece
        .load_piece_data(None)
        .map_err(|e| format(e.to_string()))?;
    let coordinates = piece
        .points
        .cast_into::<f64>()
        .ok_or_else(|| format("points are not numeric".into()))?;
    let points = coordinates
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let (connectivity, offsets) = match piece.cells.cell_verts {
        VertexNumbers::XML {
            connectivity,
            offsets,
        } => (connectivity, offsets),
        VertexNumbers::Legacy { .. } => return Err(format("legacy cell numbering".into())),
    };
    if piece.cells.types.iter().any(|t| *t != CellType::Line)
        || offsets
            .iter()
            .enumerate()
            .any(|(k, &o)| o != 2 * (k as u64 + 1))
    {
        return Err(format("cells other than lines".into()));
    }
    let lines = connectivity
        .chunks_exact(2)
        .map(|c| [c[0] as usize, c[1] as usize])
        .collect();
    Ok(Grid {
        points,
        lines,
        point_data: arrays(piece.data.point, path)?,
        cell_data: arrays(piece.data.cell, path)?,
    })
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('"', "&quot;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The `.pvd` text of a collection: each `(name, file)` one step (timestep 0, 1, …), `file` relative to
/// the collection; ParaView's time control steps through them, and `name` labels each step.
pub fn collection(entries: &[(String, String)]) -> String {
    let mut out = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (step, (name, file)) in entries.iter().enumerate() {
        let _ = writeln!(
            out,
            "    <DataSet timestep=\"{step}\" group=\"\" part=\"0\" name=\"{}\" file=\"{}\"/>",
            escape(name),
            escape(file)
        );
    }
    out.push_str("  </Collection>\n</VTKFile>\n");
    out
}

/// Creates the output directory `dir` (and its parents) if missing: called before a long computation, so
/// that an unusable directory is an error at once, not after it.
pub fn create_dir(dir: &Path) -> Result<(), VtkError> {
    std::fs::create_dir_all(dir).map_err(|source| VtkError::Directory {
        path: dir.to_path_buf(),
        source,
    })
}

/// Writes the grids into `dir` (created if missing) as `<stem>.vtu`, each atomically, then the collection
/// `dir/<collection>.pvd` listing them in order (last, so it never names a missing file); returns the
/// paths written, the collection last.
pub fn write_all(
    dir: &Path,
    collection_name: &str,
    grids: &[(String, String, Grid)],
) -> Result<Vec<PathBuf>, VtkError> {
    create_dir(dir)?;
    let mut written = Vec::new();
    let mut entries = Vec::new();
    for (stem, label, grid) in grids {
        let file = format!("{stem}.vtu");
        let path = dir.join(&file);
        write_grid(&path, grid)?;
        written.push(path);
        entries.push((label.clone(), file));
    }
    let path = dir.join(format!("{collection_name}.pvd"));
    crate::io::atomic::write_atomic(&path, collection(&entries).as_bytes()).map_err(|source| {
        VtkError::Write {
            path: path.clone(),
            source,
        }
    })?;
    written.push(path);
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Grid {
        Grid {
            points: vec![
                [0.0, 0.5, 1.0],
                [1.0 / 3.0, -2.0e-300, 7.0],
                [1e300, 0.1, -0.0],
            ],
            lines: vec![[0, 1], [1, 2]],
            point_data: vec![
                Array::scalars("radius", vec![0.5, std::f64::consts::PI, 1e-17]),
                Array::vectors(
                    "u",
                    [[1.0, 2.0, 3.0], [0.1, 0.2, 0.3], [-1.0, f64::EPSILON, 5.0]],
                ),
            ],
            cell_data: vec![Array::scalars("fn", vec![-0.25, 1.0 / 7.0])],
        }
    }

    #[test]
    fn a_grid_reads_back_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.vtu");
        write_grid(&path, &grid()).unwrap();
        assert_eq!(read_grid(&path).unwrap(), grid());
    }

    #[test]
    fn an_inconsistent_grid_is_refused_naming_the_array() {
        let mut g = grid();
        g.cell_data[0].values.pop();
        let e = to_vtu(&g).unwrap_err();
        assert!(e.contains("cell array `fn` has 1 values"), "{e}");
        let mut g = grid();
        g.lines.push([2, 3]);
        assert!(to_vtu(&g).unwrap_err().contains("line 2 joins [2, 3]"));
    }

    #[test]
    fn the_collection_lists_every_file_as_a_step_and_escapes_names() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sub");
        let written = write_all(
            &out,
            "all",
            &[
                ("a".into(), "exact".into(), grid()),
                ("b".into(), "LAF m = 1 <\"&\">".into(), grid()),
            ],
        )
        .unwrap();
        assert_eq!(written.last().unwrap(), &out.join("all.pvd"));
        let pvd = std::fs::read_to_string(out.join("all.pvd")).unwrap();
        assert!(pvd.contains("timestep=\"0\" group=\"\" part=\"0\" name=\"exact\" file=\"a.vtu\""));
        assert!(pvd.contains("timestep=\"1\" group=\"\" part=\"0\" name=\"LAF m = 1 &lt;&quot;&amp;&quot;&gt;\" file=\"b.vtu\""));
        assert_eq!(read_grid(&out.join("b.vtu")).unwrap(), grid());
    }

    #[test]
    fn a_directory_that_is_a_file_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("taken");
        std::fs::write(&file, "x").unwrap();
        let e = write_all(&file, "all", &[("a".into(), "a".into(), grid())]).unwrap_err();
        let text = e.to_string();
        assert!(
            text.starts_with(&format!(
                "{}: cannot create the VTK output directory",
                file.display()
            )),
            "{text}"
        );
    }
}
