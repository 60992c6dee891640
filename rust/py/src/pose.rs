//! Absolute poses <-> delta actions.

use crate::convert::{flat, to_array};
use crate::errors::{guarded, py_error, IntoPyResult};
use numpy::PyReadonlyArrayDyn;
use prigo_core::pose::{self, QuatOrder};
use pyo3::prelude::*;

/// Delta actions (T - 1) x 6 from absolute poses: `positions` T x 3 and `orientations`
/// T x 4 quaternions (`quat_order` "xyzw" or "wxyz") or T x 3 x 3 rotation matrices.
#[pyfunction]
#[pyo3(signature = (positions, orientations, *, quat_order="xyzw"))]
pub fn absolute_to_delta<'py>(
    py: Python<'py>,
    positions: PyReadonlyArrayDyn<'py, f64>,
    orientations: PyReadonlyArrayDyn<'py, f64>,
    quat_order: &str,
) -> PyResult<Bound<'py, PyAny>> {
    guarded(py, || {
        let p = flat(py, "positions", &positions, &[2])?;
        let o = flat(py, "orientations", &orientations, &[2, 3])?;
        if p.shape[1] != 3 {
            return Err(py_error(py, "ShapeError", format!("positions: expected (T, 3), got {:?}", p.shape)));
        }
        let order = QuatOrder::parse(quat_order).py_err(py)?;
        let rots = match o.shape.as_slice() {
            [_, 4] => o.data.chunks(4).map(|q| pose::rotation_from_quat([q[0], q[1], q[2], q[3]], order)).collect::<Result<Vec<_>, _>>(),
            [_, 3, 3] => o.data.chunks(9).map(|m| pose::rotation_from_matrix(m.try_into().expect("chunks of 9"))).collect(),
            _ => {
                return Err(py_error(
                    py,
                    "ShapeError",
                    format!("orientations: expected (T, 4) quaternions or (T, 3, 3) matrices, got {:?}", o.shape),
                ))
            }
        }
        .py_err(py)?;
        let pos: Vec<[f64; 3]> = p.data.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
        let d = pose::absolute_to_delta(&pos, &rots).py_err(py)?;
        let n = d.len();
        to_array(py, d.into_iter().flatten().collect(), &[n, 6])
    })
}

/// Integrates N x 6 deltas from the pose (p0, R0 as a 3 x 3 matrix): returns
/// ((N + 1) x 3 positions, (N + 1) x 3 x 3 rotation matrices).
#[pyfunction]
pub fn delta_to_absolute<'py>(
    py: Python<'py>,
    p0: PyReadonlyArrayDyn<'py, f64>,
    r0: PyReadonlyArrayDyn<'py, f64>,
    deltas: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    guarded(py, || {
        let p = flat(py, "p0", &p0, &[1])?;
        let r = flat(py, "r0", &r0, &[2])?;
        let d = flat(py, "deltas", &deltas, &[2])?;
        if p.shape != [3] || r.shape != [3, 3] || d.shape[1] != 6 {
            return Err(py_error(
                py,
                "ShapeError",
                format!("expected p0 (3,), r0 (3, 3), deltas (N, 6); got {:?}, {:?}, {:?}", p.shape, r.shape, d.shape),
            ));
        }
        let rot = pose::rotation_from_matrix(r.data.as_slice().try_into().expect("9 values")).py_err(py)?;
        let ds: Vec<[f64; 6]> = d.data.chunks(6).map(|c| c.try_into().expect("chunks of 6")).collect();
        let (ps, rs) = pose::delta_to_absolute([p.data[0], p.data[1], p.data[2]], rot, &ds).py_err(py)?;
        let n = ps.len();
        let mats: Vec<f64> = rs
            .iter()
            .flat_map(|r| {
                let m = r.matrix();
                (0..3).flat_map(move |i| (0..3).map(move |j| m[(i, j)]))
            })
            .collect();
        Ok((to_array(py, ps.into_iter().flatten().collect(), &[n, 3])?, to_array(py, mats, &[n, 3, 3])?))
    })
}
