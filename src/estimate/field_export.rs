//! The estimators' fluctuation fields of one network as VTK grids (`predict --vtk DIR`): one grid per
//! estimator (exact, LAF m = …), the network particles as points and the contacts as lines, and a `.pvd`
//! collection that steps through them in ParaView.
//!
//! Points: the network particles in network order, then, for each contact across the periodic boundary,
//! the image of its particle q beside p (`X_p + l`), so that every line is drawn at its true length; an
//! image carries the data of its particle and `image = 1`. Point data: `id`, `image`, `radius` (for a
//! Glyph filter drawing spheres), and per probe P (`isotropic`, `pure-shear`) the fluctuation `u_P` and
//! `Romega_P` (`u′` and `R ω′` per unit probe strain, in the file's length unit, less the field's mean
//! translation, `model::fluctuation`), and in a LAF grid `deviation_P` = |u′_LAF − u′_exact| / rms(u′_exact).
//! Cell data: `periodic` (0 or 1), and per probe `fn_P`, the normal force `f·n` (positive in tension), and
//! `ft_P`, the tangential force vector, both `f / kn` per unit probe strain.

use std::path::{Path, PathBuf};

use nalgebra::Vector6;

use crate::estimate::predict::EstimatedFields;
use crate::io::vtk::{self, Array, Grid, VtkError};
use crate::model::field::Field;
use crate::model::fluctuation::{self, Part, Probe};
use crate::model::network::Network;

/// The name of the collection file in the output directory.
pub const COLLECTION: &str = "fields";

/// One estimator's field with the file stem and label it is written under.
struct Named<'a> {
    stem: String,
    label: String,
    field: &'a Field,
    laf: bool,
}

fn xyz(v: nalgebra::Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The grids of every field of a prediction, as `(file stem, label, grid)`: `exact` first, then `laf-mM`.
pub fn grids(network: &Network, fields: &EstimatedFields) -> Vec<(String, String, Grid)> {
    let mut named = Vec::new();
    if let Some(f) = &fields.exact {
        named.push(Named {
            stem: "exact".into(),
            label: "exact".into(),
            field: f,
            laf: false,
        });
    }
    for (m, f) in &fields.laf {
        named.push(Named {
            stem: format!("laf-m{m}"),
            label: format!("LAF m = {m}"),
            field: f,
            laf: true,
        });
    }
    // The exact responses, the reference of every deviation.
    let reference: Option<Vec<Vec<Vector6<f64>>>> = fields.exact.as_ref().map(|f| {
        Probe::BOTH
            .iter()
            .map(|&p| fluctuation::without_mean_translation(&fluctuation::response(f, p)))
            .collect()
    });

    // Points and lines are the same in every grid.
    let mut points: Vec<[f64; 3]> = network.position.iter().map(|x| xyz(*x)).collect();
    let mut source: Vec<usize> = (0..network.len()).collect();
    let mut lines = Vec::with_capacity(network.contacts.len());
    let mut periodic = Vec::with_capacity(network.contacts.len());
    for c in &network.contacts {
        if c.shift == [0, 0, 0] {
            lines.push([c.p, c.q]);
            periodic.push(0.0);
        } else {
            lines.push([c.p, points.len()]);
            points.push(xyz(network.position[c.p] + c.branch));
            source.push(c.q);
            periodic.push(1.0);
        }
    }
    let per_point = |values: &[f64]| -> Vec<f64> { source.iter().map(|&i| values[i]).collect() };
    let ids: Vec<f64> = network.ids.iter().map(|&i| i as f64).collect();
    let image: Vec<f64> = (0..points.len())
        .map(|k| if k < network.len() { 0.0 } else { 1.0 })
        .collect();

    named
        .into_iter()
        .map(|n| {
            let mut point_data = vec![
                Array::scalars("id", per_point(&ids)),
                Array::scalars("image", image.clone()),
                Array::scalars("radius", per_point(&network.radius)),
            ];
            let mut cell_data = vec![Array::scalars("periodic", periodic.clone())];
            for (k, &probe) in Probe::BOTH.iter().enumerate() {
                let r =
                    fluctuation::without_mean_translation(&fluctuation::response(n.field, probe));
                let part = |part: Part| {
                    source
                        .iter()
                        .map(|&i| xyz(part.of(&r[i])))
                        .collect::<Vec<_>>()
                };
                point_data.push(Array::vectors(
                    format!("u_{}", probe.name()),
                    part(Part::Displacement),
                ));
                point_data.push(Array::vectors(
                    format!("Romega_{}", probe.name()),
                    part(Part::Rotation),
                ));
                if n.laf
                    && let Some(d) = reference
                        .as_ref()
                        .and_then(|e| fluctuation::deviation(&r, &e[k]))
                {
                    point_data.push(Array::scalars(
                        format!("deviation_{}", probe.name()),
                        per_point(&d),
                    ));
                }
                let (normal, tangential): (Vec<f64>, Vec<[f64; 3]>) = fields
                    .elements
                    .iter()
                    .map(|e| {
                        let (fnormal, ft) =
                            fluctuation::contact_force(e, &n.field[e.p], &n.field[e.q], probe);
                        (fnormal, xyz(ft))
                    })
                    .unzip();
                cell_data.push(Array::scalars(format!("fn_{}", probe.name()), normal));
                cell_data.push(Array::vectors(format!("ft_{}", probe.name()), tangential));
            }
            (
                n.stem,
                n.label,
                Grid {
                    points: points.clone(),
                    lines: lines.clone(),
                    point_data,
                    cell_data,
                },
            )
        })
        .collect()
}

/// Writes the grids of a prediction's fields into `dir` (`exact.vtu`, `laf-mM.vtu`, then `fields.pvd`),
/// each file atomically; returns the paths written.
pub fn write(
    dir: &Path,
    network: &Network,
    fields: &EstimatedFields,
) -> Result<Vec<PathBuf>, VtkError> {
    vtk::write_all(dir, COLLECTION, &grids(network, fields))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::method::{Basis, Method};
    use crate::estimate::predict::{PredictOptions, predict_with_fields};
    use crate::io::assembly::Assembly;
    use crate::model::mandel;
    use crate::progress::Silent;

    /// Relative agreement of two arrays, against the larger of their norms (1e-12: the file holds the
    /// same `f64`s, so only the test's own recomputation rounds).
    fn close(a: &[f64], b: &[f64]) -> bool {
        let scale = a.iter().chain(b).fold(0.0f64, |m, x| m.max(x.abs()));
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-12 * scale)
    }

    #[test]
    fn the_files_read_back_hold_the_predicted_fields_and_forces() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/jammed-z6-500");
        let network = Network::from_assembly(&Assembly::read(&dir).unwrap());
        let options = PredictOptions::new(0.8, vec![1, 2]);
        let (prediction, fields) = predict_with_fields(&network, &options, &Silent).unwrap();
        let out = tempfile::tempdir().unwrap();
        let written = write(&out.path().join("vtk"), &network, &fields).unwrap();
        let names: Vec<String> = written
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            ["exact.vtu", "laf-m1.vtu", "laf-m2.vtu", "fields.pvd"]
        );

        let n = network.len();
        let periodic = network
            .contacts
            .iter()
            .filter(|c| c.shift != [0, 0, 0])
            .count();
        assert!(periodic > 0, "the fixture has contacts across the boundary");
        let exact = fields.exact.as_ref().unwrap();
        let by_name: [(&str, &Field, Option<usize>); 3] = [
            ("exact.vtu", exact, None),
            ("laf-m1.vtu", &fields.laf[0].1, Some(1)),
            ("laf-m2.vtu", &fields.laf[1].1, Some(2)),
        ];
        for (file, field, m) in by_name {
            let g = vtk::read_grid(&out.path().join("vtk").join(file)).unwrap();
            assert_eq!(g.points.len(), n + periodic, "{file}");
            assert_eq!(g.lines.len(), network.contacts.len());
            let scalar = |name: &str| g.point_array(name).unwrap().values.clone();
            let radius = scalar("radius");
            let image = scalar("image");
            let id = scalar("id");
            // Every line has its true length: the branch vector, images included.
            for (c, l) in network.contacts.iter().zip(&g.lines) {
                let (a, b) = (g.points[l[0]], g.points[l[1]]);
                let d = nalgebra::Vector3::new(b[0] - a[0], b[1] - a[1], b[2] - a[2]);
                assert!((d - c.branch).norm() <= 1e-12 * c.branch.norm());
                assert_eq!(id[l[1]], network.ids[c.q] as f64);
                assert_eq!(radius[l[1]], network.radius[c.q]);
                assert_eq!(image[l[1]], if c.shift == [0, 0, 0] { 0.0 } else { 1.0 });
            }
            for probe in Probe::BOTH {
                let e = probe.strain();
                // The field times the probe, less its mean translation, computed here from the raw field.
                let mut mean = nalgebra::Vector3::zeros();
                for u in field {
                    mean += (u * e).fixed_rows::<3>(0);
                }
                mean /= n as f64;
                let want_u: Vec<f64> = field
                    .iter()
                    .flat_map(|u| {
                        let v = (u * e).fixed_rows::<3>(0) - mean;
                        [v.x, v.y, v.z]
                    })
                    .collect();
                let want_w: Vec<f64> = field
                    .iter()
                    .flat_map(|u| {
                        let v = (u * e).fixed_rows::<3>(3).into_owned();
                        [v.x, v.y, v.z]
                    })
                    .collect();
                let got = |name: String| g.point_array(&name).unwrap().values[..3 * n].to_vec();
                assert!(
                    close(&got(format!("u_{}", probe.name())), &want_u),
                    "{file}"
                );
                assert!(
                    close(&got(format!("Romega_{}", probe.name())), &want_w),
                    "{file}"
                );

                // The forces are those of the estimator's stress (Eq. 4): ε̂ᵀ M ε̂ = (1/V) Σ f·(ε l).
                let normal = g.cell_array(&format!("fn_{}", probe.name())).unwrap();
                let tangential = g.cell_array(&format!("ft_{}", probe.name())).unwrap();
                let strain = mandel::from_mandel(&e);
                let mut work = 0.0;
                for (k, c) in network.contacts.iter().enumerate() {
                    let t = &tangential.values[3 * k..3 * k + 3];
                    let f = c.branch.normalize() * normal.values[k]
                        + nalgebra::Vector3::new(t[0], t[1], t[2]);
                    assert!(
                        t.iter()
                            .zip(c.branch.iter())
                            .map(|(a, b)| a * b)
                            .sum::<f64>()
                            .abs()
                            <= 1e-12 * f.norm() * c.branch.norm()
                    );
                    work += f.dot(&(strain * c.branch));
                }
                let method = if m.is_some() {
                    Method::Laf
                } else {
                    Method::Exact
                };
                let row = prediction.get(method, m, Basis::Stress).unwrap();
                let stiffness = nalgebra::Matrix6::from_fn(|i, j| row.stiffness.unwrap()[i][j]);
                // The rows are M R̄/kn with kn = 1.
                let want = (e.transpose() * stiffness * e)[0] / network.mean_radius();
                assert!(
                    (work / network.volume - want).abs() <= 1e-10 * want.abs(),
                    "{file} {probe:?}"
                );

                let deviation = g.point_array(&format!("deviation_{}", probe.name()));
                match m {
                    None => assert!(deviation.is_none()),
                    Some(_) => {
                        let ex = fluctuation::without_mean_translation(&fluctuation::response(
                            exact, probe,
                        ));
                        let rms = (ex
                            .iter()
                            .map(|v| v.fixed_rows::<3>(0).norm_squared())
                            .sum::<f64>()
                            / n as f64)
                            .sqrt();
                        let want: Vec<f64> = (0..n)
                            .map(|i| {
                                (want_u[3 * i..3 * i + 3].iter().zip(ex[i].iter()))
                                    .map(|(a, b)| (a - b).powi(2))
                                    .sum::<f64>()
                                    .sqrt()
                                    / rms
                            })
                            .collect();
                        assert!(close(&deviation.unwrap().values[..n], &want), "{file}");
                    }
                }
            }
        }
    }
}
