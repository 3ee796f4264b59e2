//! Python bindings of lafield (`lafield._native`): a thin layer over the library. Arrays are checked
//! for shape and dtype here; everything else (validation, rattlers, solves) is the library's, with its
//! messages. Solves run on a worker thread with the GIL released; Ctrl-C stops them before the exact
//! solve or before the next shell of an LAF order.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use clap::ValueEnum;
use lafield::estimate::PredictError;
use lafield::estimate::exact::{self, ExactOptions};
use lafield::estimate::laf;
use lafield::estimate::predict::{self as predictor, AssemblySummary, PredictOptions};
use lafield::estimate::prestress::ReferenceForces;
use lafield::io::assembly::{Assembly, AssemblyError, ExtraColumns, MaxGap, ReadOptions, Rows};
use lafield::model::contact::{self, ContactLaw, Convention};
use lafield::model::network::{self, Network};
use nalgebra::{Matrix3, Vector3};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyReadonlyArray2};
use pyo3::exceptions::{PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// Transparent huge pages for the solvers' large vectors, as in `lafield-validate` (`lafield::huge_pages`).
#[global_allocator]
static ALLOCATOR: lafield::huge_pages::HugePages = lafield::huge_pages::HugePages;

/// An assembly error as a Python exception: files that cannot be read or written are `OSError`,
/// everything else is bad input, `ValueError`, with the library's message (file or array, line or row, id).
fn assembly_err(e: AssemblyError) -> PyErr {
    match e {
        AssemblyError::Read { .. } | AssemblyError::Write { .. } => {
            PyOSError::new_err(e.to_string())
        }
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// A prediction error: bad options and empty networks are `ValueError`; a failed solve `RuntimeError`;
/// an interrupted one `KeyboardInterrupt`.
fn predict_err(e: PredictError) -> PyErr {
    match e {
        PredictError::NotConverged { .. } => PyRuntimeError::new_err(e.to_string()),
        PredictError::Cancelled => PyKeyboardInterrupt::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// `numpy.asarray(obj, dtype)` as a 2-D array of `cols` columns (a 1-D array when `cols == 0`), or a
/// `ValueError` naming the argument and the shape it has.
fn array2<'py>(
    py: Python<'py>,
    obj: &Bound<'py, PyAny>,
    name: &str,
    dtype: &str,
    rows: Option<usize>,
    cols: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (obj,))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if dtype == "int64" && !matches!(kind.as_str(), "i" | "u") {
        return Err(PyValueError::new_err(format!(
            "{name} must be an integer array (got dtype {})",
            arr.getattr("dtype")?.str()?
        )));
    }
    if dtype == "float64" && !matches!(kind.as_str(), "f" | "i" | "u") {
        return Err(PyValueError::new_err(format!(
            "{name} must be a real array (got dtype {})",
            arr.getattr("dtype")?.str()?
        )));
    }
    let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
    let want = match rows {
        Some(n) => format!("({n}, {cols})"),
        None => format!("({}, {cols})", if name == "positions" { "N" } else { "M" }),
    };
    let ok = shape.len() == 2 && shape[1] == cols && rows.is_none_or(|n| shape[0] == n)
        // An empty list of contacts arrives as shape (0,).
        || (shape == [0] && rows.is_none());
    if !ok {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape {want}, got {}",
            tuple(&shape)
        )));
    }
    let arr = arr.call_method1("astype", (dtype,))?;
    np.call_method1("reshape", (arr, (-1i64, cols as i64)))
}

/// `numpy.asarray(obj)` as a 1-D vector of `n` entries of `dtype` (`float64` or `int64`), or a
/// `ValueError` naming the argument.
fn array1<'py>(
    py: Python<'py>,
    obj: &Bound<'py, PyAny>,
    name: &str,
    dtype: &str,
    n: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (obj,))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    let allowed: &[&str] = if dtype == "int64" {
        &["i", "u"]
    } else {
        &["f", "i", "u"]
    };
    if !allowed.contains(&kind.as_str()) {
        return Err(PyValueError::new_err(format!(
            "{name} must be an array of {} (got dtype {})",
            if dtype == "int64" {
                "integers"
            } else {
                "real numbers"
            },
            arr.getattr("dtype")?.str()?
        )));
    }
    let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
    if shape != [n] {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape ({n},), got {}",
            tuple(&shape)
        )));
    }
    arr.call_method1("tolist", ())
}

/// A shape as Python prints it: `(27, 2)`, `(5,)`.
fn tuple(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

fn rows_f64(arr: &Bound<'_, PyAny>) -> PyResult<Vec<Vec<f64>>> {
    let a: PyReadonlyArray2<'_, f64> = arr.extract()?;
    Ok(a.as_array().outer_iter().map(|r| r.to_vec()).collect())
}

fn rows_i64(arr: &Bound<'_, PyAny>) -> PyResult<Vec<Vec<i64>>> {
    let a: PyReadonlyArray2<'_, i64> = arr.extract()?;
    Ok(a.as_array().outer_iter().map(|r| r.to_vec()).collect())
}

/// A Python value from JSON text (the library's serde output, so dicts match the CLI's `--json`).
fn from_json<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

/// Runs `work` on a scoped thread with the GIL released; checks for signals every 50 ms and, on Ctrl-C,
/// sets `cancel` (the library stops at its next check) and raises `KeyboardInterrupt` once it has stopped.
fn run_released<T: Send>(
    py: Python<'_>,
    cancel: &Arc<AtomicBool>,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    std::thread::scope(|scope| {
        let (tx, rx) = mpsc::channel();
        // A Receiver is Send but not Sync; the mutex lets the GIL-free closure borrow it.
        let rx = std::sync::Mutex::new(rx);
        let handle = scope.spawn(move || {
            let out = work();
            let _ = tx.send(());
            out
        });
        loop {
            let done = py.detach(|| {
                match rx
                    .lock()
                    .expect("never poisoned")
                    .recv_timeout(Duration::from_millis(50))
                {
                    Ok(()) | Err(mpsc::RecvTimeoutError::Disconnected) => true,
                    Err(mpsc::RecvTimeoutError::Timeout) => false,
                }
            });
            if done {
                break;
            }
            if let Err(interrupt) = py.check_signals() {
                cancel.store(true, Ordering::Relaxed);
                let _ = py.detach(|| handle.join());
                return Err(interrupt);
            }
        }
        py.detach(|| handle.join()).map_err(|_| {
            PyRuntimeError::new_err("lafield: the solver panicked (a bug: please report it)")
        })
    })
}

/// A periodic sphere assembly: particles, contacts with their image shifts, the cell.
#[pyclass(name = "Assembly", module = "lafield._native")]
#[derive(Clone)]
pub struct PyAssembly {
    inner: Assembly,
}

#[pymethods]
impl PyAssembly {
    /// Builds and validates an assembly from arrays (see the stub for the argument shapes).
    #[new]
    #[pyo3(signature = (positions, radii, contacts, shifts, cell, ids=None, forces=None, overlaps=None, meta=None, max_gap=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        positions: &Bound<'_, PyAny>,
        radii: &Bound<'_, PyAny>,
        contacts: &Bound<'_, PyAny>,
        shifts: &Bound<'_, PyAny>,
        cell: &Bound<'_, PyAny>,
        ids: Option<&Bound<'_, PyAny>>,
        forces: Option<&Bound<'_, PyAny>>,
        overlaps: Option<&Bound<'_, PyAny>>,
        meta: Option<&Bound<'_, PyDict>>,
        max_gap: Option<f64>,
    ) -> PyResult<Self> {
        let pos = rows_f64(&array2(py, positions, "positions", "float64", None, 3)?)?;
        let n = pos.len();
        let rad: Vec<f64> = array1(py, radii, "radii", "float64", n)?.extract()?;
        let ids: Vec<i64> = match ids {
            None => (0..n as i64).collect(),
            Some(obj) => array1(py, obj, "ids", "int64", n)?.extract()?,
        };
        let pairs = rows_i64(&array2(py, contacts, "contacts", "int64", None, 2)?)?;
        let m = pairs.len();
        let shifts = rows_i64(&array2(py, shifts, "shifts", "int64", Some(m), 3)?)?;
        let h = rows_f64(&array2(py, cell, "cell", "float64", Some(3), 3)?)?;
        let mut rows = Vec::with_capacity(m);
        for (k, (pq, s)) in pairs.iter().zip(&shifts).enumerate() {
            let mut shift = [0i32; 3];
            for (d, slot) in shift.iter_mut().enumerate() {
                *slot = i32::try_from(s[d]).map_err(|_| {
                    PyValueError::new_err(format!(
                        "shifts[{k}][{d}] = {} does not fit in i32",
                        s[d]
                    ))
                })?;
            }
            rows.push((pq[0], pq[1], shift));
        }
        let particles: Vec<(i64, [f64; 4])> = ids
            .iter()
            .zip(&pos)
            .zip(&rad)
            .map(|((&id, x), &r)| (id, [x[0], x[1], x[2], r]))
            .collect();
        let cell = Matrix3::from_fn(|i, j| h[i][j]);
        let mut inner = Assembly::from_rows(
            Rows {
                particles: &particles,
                contacts: &rows,
                cell,
            },
            read_options(max_gap),
        )
        .map_err(assembly_err)?;
        let mut extra = ExtraColumns::default();
        let mut columns: Vec<Vec<String>> = vec![Vec::new(); m];
        if let Some(f) = forces {
            let f = rows_f64(&array2(py, f, "forces", "float64", Some(m), 3)?)?;
            extra.names.extend(["fx", "fy", "fz"].map(String::from));
            for (k, row) in f.iter().enumerate() {
                check_finite("forces", k, row)?;
                columns[k].extend(row.iter().map(|x| format!("{x:?}")));
            }
        }
        if let Some(o) = overlaps {
            let o: Vec<f64> = array1(py, o, "overlaps", "float64", m)?.extract()?;
            extra.names.push("overlap".into());
            for (k, x) in o.iter().enumerate() {
                check_finite("overlaps", k, &[*x])?;
                columns[k].push(format!("{x:?}"));
            }
        }
        if !extra.names.is_empty() {
            extra.rows = columns;
            inner.contact_extra = extra;
        }
        if let Some(meta) = meta {
            let text: String = py
                .import("json")?
                .call_method1("dumps", (meta,))?
                .extract()?;
            let value: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| PyValueError::new_err(format!("meta: {e}")))?;
            if let serde_json::Value::Object(map) = value {
                if map.contains_key("cell") {
                    return Err(PyValueError::new_err(
                        "meta must not hold `cell`: give the cell as the `cell` argument",
                    ));
                }
                inner.meta = map;
            }
        }
        Ok(Self { inner })
    }

    /// Reads and validates an assembly directory (`particles.csv`, `contacts.csv`, `meta.json`).
    #[staticmethod]
    #[pyo3(signature = (dir, max_gap=None))]
    fn read(dir: PathBuf, max_gap: Option<f64>) -> PyResult<Self> {
        Ok(Self {
            inner: Assembly::read_with(&dir, read_options(max_gap)).map_err(assembly_err)?,
        })
    }

    /// Writes the three files into `dir` (created if missing) with shortest round-trip floats.
    fn write(&self, dir: PathBuf) -> PyResult<()> {
        self.inner.write(&dir).map_err(assembly_err)
    }

    /// Particle, contact, rattler, coordination, solid-fraction and fabric statistics (`stats --json`).
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = network::statistics(&self.inner);
        from_json(
            py,
            &serde_json::to_string(&s).expect("statistics serialise"),
        )
    }

    /// The non-rattler network as an assembly (rattlers removed iteratively; extra columns kept).
    fn network(&self) -> Self {
        Self {
            inner: lafield::dem::network_assembly(&self.inner),
        }
    }

    /// Particle ids, (N,) int64.
    #[getter]
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        Array1::from_iter(self.inner.particles.iter().map(|p| p.id))
            .into_pyarray(py)
            .into_any()
    }

    /// Centres, (N, 3).
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let p = &self.inner.particles;
        Array2::from_shape_fn((p.len(), 3), |(i, d)| p[i].position[d])
            .into_pyarray(py)
            .into_any()
    }

    /// Radii, (N,).
    #[getter]
    fn radii<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        Array1::from_iter(self.inner.particles.iter().map(|p| p.radius))
            .into_pyarray(py)
            .into_any()
    }

    /// Contacts as particle ids, (M, 2) int64.
    #[getter]
    fn contacts<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let a = &self.inner;
        Array2::from_shape_fn((a.contacts.len(), 2), |(k, e)| {
            let c = &a.contacts[k];
            a.particles[if e == 0 { c.p } else { c.q }].id
        })
        .into_pyarray(py)
        .into_any()
    }

    /// Image shifts of q, (M, 3) int64.
    #[getter]
    fn shifts<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let c = &self.inner.contacts;
        Array2::from_shape_fn((c.len(), 3), |(k, d)| i64::from(c[k].shift[d]))
            .into_pyarray(py)
            .into_any()
    }

    /// The cell H, (3, 3); its columns are the cell vectors.
    #[getter]
    fn cell<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let h = self.inner.cell;
        Array2::from_shape_fn((3, 3), |(i, j)| h[(i, j)])
            .into_pyarray(py)
            .into_any()
    }

    /// The keys of meta.json other than `cell`.
    #[getter]
    fn meta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        from_json(
            py,
            &serde_json::Value::Object(self.inner.meta.clone()).to_string(),
        )
    }

    /// The extra contact columns (e.g. `fx`, `fy`, `fz`, `overlap`) as strings, by name.
    #[getter]
    fn contact_columns<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let extra = &self.inner.contact_extra;
        for (j, name) in extra.names.iter().enumerate() {
            let col: Vec<&str> = extra.rows.iter().map(|r| r[j].as_str()).collect();
            d.set_item(name, PyList::new(py, col)?)?;
        }
        Ok(d)
    }

    fn __len__(&self) -> usize {
        self.inner.particles.len()
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }

    fn __repr__(&self) -> String {
        format!(
            "Assembly({} particles, {} contacts)",
            self.inner.particles.len(),
            self.inner.contacts.len()
        )
    }
}

fn check_finite(name: &str, row: usize, values: &[f64]) -> PyResult<()> {
    match values.iter().find(|x| !x.is_finite()) {
        Some(x) => Err(PyValueError::new_err(format!(
            "{name}:{row}: {x:?}: only finite numbers are allowed"
        ))),
        None => Ok(()),
    }
}

/// The reader's options for a user's `max_gap`: `None` detects the precision from the file's digits
/// (arrays carry none: the strict rule), a number is the largest accepted gap, absolute.
fn read_options(max_gap: Option<f64>) -> ReadOptions {
    ReadOptions {
        max_gap: max_gap.map_or(MaxGap::Detect, MaxGap::Absolute),
        ..ReadOptions::default()
    }
}

/// A library name (`Convention`, `LeverArm`, `ReferenceForces`: their `--convention`, `--lever`,
/// `--prestress` spellings) parsed by its own `ValueEnum`, or a `ValueError` listing the accepted ones.
fn choice<T: ValueEnum>(what: &str, name: &str) -> PyResult<T> {
    T::from_str(name, false).map_err(|_| {
        let names: Vec<String> = T::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value())
            .map(|v| format!("{:?}", v.get_name()))
            .collect();
        let expected = match names.split_last() {
            Some((last, [])) => last.clone(),
            Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
            None => String::new(),
        };
        PyValueError::new_err(format!("{what} {name:?}: expected {expected}"))
    })
}

/// The reference forces per unit kn, as `predict --prestress` takes them (kn from meta.json).
fn prestress_forces(
    assembly: &Assembly,
    network: &Network,
    source: &str,
    lever: &str,
) -> PyResult<predictor::Prestress> {
    let source = choice::<ReferenceForces>("prestress", source).map_err(|_| {
        PyValueError::new_err(format!(
            "prestress {source:?}: expected None, \"columns\" or \"overlaps\""
        ))
    })?;
    predictor::prestress_per_unit_kn(assembly, network, source, choice("lever", lever)?)
        .map_err(|e| PyValueError::new_err(chain(&e)))
}

/// An error and its causes, `: `-separated (Python shows one message).
fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}

/// Every estimator on the non-rattler network; returns the `predict --json` object as a dict.
#[pyfunction]
#[pyo3(signature = (assembly, kt_kn=0.8, shells=vec![1, 2, 3], exact=true, convention="paper", prestress=None, lever="mid-overlap", tolerance=1e-10))]
#[allow(clippy::too_many_arguments)]
fn predict<'py>(
    py: Python<'py>,
    assembly: &PyAssembly,
    kt_kn: f64,
    shells: Vec<usize>,
    exact: bool,
    convention: &str,
    prestress: Option<&str>,
    lever: &str,
    tolerance: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let a = &assembly.inner;
    let conv: Convention = choice("convention", convention)?;
    let cancel = Arc::new(AtomicBool::new(false));
    let mut options = PredictOptions::new(kt_kn, shells);
    options.exact = exact;
    options.exact_options.tolerance = tolerance;
    options.convention = conv;
    options.cancel = Some(cancel.clone());
    let (stats, network) = run_released(py, &cancel, || {
        (network::statistics(a), Network::from_assembly(a))
    })?;
    if let Some(source) = prestress {
        options.prestress = Some(prestress_forces(a, &network, source, lever)?);
    }
    let p = run_released(py, &cancel, || predictor::predict(&network, &options))?
        .map_err(predict_err)?;
    let value = serde_json::json!({"assembly": AssemblySummary::from(&stats), "kt_kn": p.kt_kn,
        "estimates": p.estimates, "shells": p.shells, "exact": p.exact});
    from_json(py, &value.to_string())
}

/// The fluctuation fields U' of the exact solution and of the LAF of each shell order, on the network.
#[pyfunction]
#[pyo3(signature = (assembly, kt_kn=0.8, shells=vec![1, 2, 3], exact=true, convention="paper", tolerance=1e-10))]
fn fields<'py>(
    py: Python<'py>,
    assembly: &PyAssembly,
    kt_kn: f64,
    shells: Vec<usize>,
    exact: bool,
    convention: &str,
    tolerance: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let a = &assembly.inner;
    if !(kt_kn.is_finite() && kt_kn >= 0.0) {
        return Err(predict_err(PredictError::BadStiffnessRatio(kt_kn)));
    }
    if let Some(&m) = shells.iter().find(|&&m| m == 0) {
        return Err(predict_err(PredictError::BadShellOrder(m)));
    }
    let conv: Convention = choice("convention", convention)?;
    if !conv.is_symmetric() && !shells.is_empty() {
        return Err(predict_err(PredictError::AsymmetricShells(conv)));
    }
    let cancel = Arc::new(AtomicBool::new(false));
    let law = ContactLaw::with_ratio(kt_kn);
    let network = run_released(py, &cancel, || Network::from_assembly(a))?;
    if network.is_empty() {
        return Err(predict_err(PredictError::EmptyNetwork));
    }
    let elements = contact::elements_with(&network, &law, conv);
    let options = ExactOptions {
        tolerance,
        ..ExactOptions::default()
    };
    let out = PyDict::new(py);
    let n = network.len();
    out.set_item(
        "ids",
        Array1::from_vec(network.ids.clone()).into_pyarray(py),
    )?;
    let to_array = |field: &[nalgebra::Matrix6<f64>]| {
        // [probe, particle, dof]: field[p] has dofs as rows and probes as columns.
        Array3::from_shape_fn((6, n, 6), |(b, p, d)| field[p][(d, b)])
    };
    if exact {
        let solution = run_released(py, &cancel, || exact::solve(&network, &elements, &options))?
            .map_err(predict_err)?;
        out.set_item("exact", to_array(&solution.field).into_pyarray(py))?;
    }
    for m in shells {
        let solution = run_released(py, &cancel, || {
            laf::solve(
                &network,
                &elements,
                &law,
                m,
                faer::Par::rayon(0),
                &lafield::progress::Silent,
            )
        })?;
        out.set_item(
            format!("laf-{m}"),
            to_array(&solution.field).into_pyarray(py),
        )?;
    }
    Ok(out)
}

/// The compiled half of the `lafield` package.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyAssembly>()?;
    m.add_function(wrap_pyfunction!(predict, m)?)?;
    m.add_function(wrap_pyfunction!(fields, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
