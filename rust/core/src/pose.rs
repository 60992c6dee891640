//! Absolute end-effector poses to delta actions, so that hard labels work on datasets
//! that store absolute poses (CALVIN keeps both kinds).
//!
//! Delta k goes from pose k to pose k+1: translation p_{k+1} - p_k and rotation
//! R_{k+1} R_k^T as an axis-angle vector, both in the base frame (the frame of
//! robosuite's OSC_POSE deltas).

use crate::error::{check_finite, Error, Result};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Component order of a quaternion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QuatOrder {
    /// (x, y, z, w): robosuite, scipy.
    Xyzw,
    /// (w, x, y, z): MuJoCo.
    Wxyz,
}

impl QuatOrder {
    pub const NAMES: [&'static str; 2] = ["xyzw", "wxyz"];

    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "xyzw" => Ok(QuatOrder::Xyzw),
            "wxyz" => Ok(QuatOrder::Wxyz),
            _ => Err(Error::unknown("quaternion order", name, &Self::NAMES)),
        }
    }
}

/// Rotation of a quaternion (normalized here); a zero or non-finite one is an error.
pub fn rotation_from_quat(q: [f64; 4], order: QuatOrder) -> Result<Rotation3<f64>> {
    check_finite("quaternion", &q)?;
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n < 1e-9 {
        return Err(Error::config(format!("quaternion {q:?} has zero norm")));
    }
    let (w, x, y, z) = match order {
        QuatOrder::Xyzw => (q[3], q[0], q[1], q[2]),
        QuatOrder::Wxyz => (q[0], q[1], q[2], q[3]),
    };
    let uq = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    Ok(uq.to_rotation_matrix())
}

/// Rotation of a row-major 3 x 3 matrix, which must be orthonormal with det +1
/// (within 1e-6).
pub fn rotation_from_matrix(m: [f64; 9]) -> Result<Rotation3<f64>> {
    check_finite("rotation matrix", &m)?;
    let mat = Matrix3::from_row_slice(&m);
    let err = (mat.transpose() * mat - Matrix3::identity()).abs().max();
    if err > 1e-6 || (mat.determinant() - 1.0).abs() > 1e-6 {
        return Err(Error::config(format!(
            "matrix is not a rotation (|R^T R - I| = {err:.2e}, det = {:.6})",
            mat.determinant()
        )));
    }
    Ok(Rotation3::from_matrix_unchecked(mat))
}

/// Delta actions (dx, dy, dz, rx, ry, rz) between consecutive poses: T poses give
/// T - 1 deltas.
pub fn absolute_to_delta(positions: &[[f64; 3]], rotations: &[Rotation3<f64>]) -> Result<Vec<[f64; 6]>> {
    if positions.len() != rotations.len() {
        return Err(Error::shape(
            "rotations",
            format!("({}, ...) to match the positions", positions.len()),
            format!("({}, ...)", rotations.len()),
        ));
    }
    check_finite("positions", positions.as_flattened())?;
    Ok(positions
        .windows(2)
        .zip(rotations.windows(2))
        .map(|(p, r)| {
            let dr = (r[1] * r[0].inverse()).scaled_axis();
            [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2], dr.x, dr.y, dr.z]
        })
        .collect())
}

/// Inverse of [`absolute_to_delta`]: integrates deltas from the pose (p0, r0).
pub fn delta_to_absolute(p0: [f64; 3], r0: Rotation3<f64>, deltas: &[[f64; 6]]) -> Result<(Vec<[f64; 3]>, Vec<Rotation3<f64>>)> {
    check_finite("deltas", deltas.as_flattened())?;
    let mut ps = vec![p0];
    let mut rs = vec![r0];
    for d in deltas {
        let p = ps[ps.len() - 1];
        ps.push([p[0] + d[0], p[1] + d[1], p[2] + d[2]]);
        let r = Rotation3::from_scaled_axis(Vector3::new(d[3], d[4], d[5])) * rs[rs.len() - 1];
        rs.push(r);
    }
    Ok((ps, rs))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn round_trip_random_trajectories() {
        let mut rng = Rng::new(3);
        for _ in 0..50 {
            let t = 20;
            let p0 = [rng.normal(), rng.normal(), rng.normal()];
            // Steps below pi so the axis-angle of each delta is unique.
            let deltas: Vec<[f64; 6]> = (0..t).map(|_| [0.0; 6].map(|_| (0.5 * rng.normal()).clamp(-1.5, 1.5))).collect();
            let r0 = Rotation3::from_scaled_axis(Vector3::new(rng.normal(), rng.normal(), rng.normal()));
            let (ps, rs) = delta_to_absolute(p0, r0, &deltas).unwrap();
            let back = absolute_to_delta(&ps, &rs).unwrap();
            for (a, b) in deltas.iter().zip(&back) {
                for i in 0..6 {
                    assert!((a[i] - b[i]).abs() < 1e-9, "{a:?} vs {b:?}");
                }
            }
        }
    }

    #[test]
    fn base_frame_rotation_delta() {
        // A 90 degree yaw after a 90 degree roll: the delta is the yaw, in the base frame.
        let r0 = Rotation3::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        let r1 = Rotation3::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2) * r0;
        let d = absolute_to_delta(&[[0.0; 3], [0.1, 0.0, 0.0]], &[r0, r1]).unwrap();
        let want = [0.1, 0.0, 0.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2];
        for i in 0..6 {
            assert!((d[0][i] - want[i]).abs() < 1e-12, "{:?}", d[0]);
        }
    }

    #[test]
    fn quaternion_orders_agree() {
        let r = rotation_from_quat([0.1, 0.2, 0.3, 0.9], QuatOrder::Xyzw).unwrap();
        let s = rotation_from_quat([0.9, 0.1, 0.2, 0.3], QuatOrder::Wxyz).unwrap();
        assert!((r.matrix() - s.matrix()).abs().max() < 1e-12);
        assert!(rotation_from_quat([0.0; 4], QuatOrder::Xyzw).is_err());
        assert!(rotation_from_matrix([2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).is_err());
        let m = r.matrix();
        let rows = [m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 0)], m[(1, 1)], m[(1, 2)], m[(2, 0)], m[(2, 1)], m[(2, 2)]];
        assert!((rotation_from_matrix(rows).unwrap().matrix() - m).abs().max() < 1e-12);
    }
}
