//! robosuite 1.5.2's OSC_POSE arm controller (delta input in the base frame, fixed
//! impedance, decoupled position/orientation, nullspace term) and its Panda gripper
//! controller, as pure functions of the state robosuite reads from MuJoCo.
//!
//! Each function cites the robosuite code it mirrors. Where robosuite computes in float32
//! (`transform_utils.quat2mat`) this does too, so that the goal, and hence every torque,
//! matches to rounding rather than to 1e-7.

use nalgebra::{DMatrix, Matrix3, SMatrix, SVector, Vector3};

/// Arm joints handled by the native controller (robosuite's Panda).
pub const ARM_DOF: usize = 7;

pub type Mat7 = SMatrix<f64, ARM_DOF, ARM_DOF>;
pub type Vec7 = SVector<f64, ARM_DOF>;
pub type Jac = SMatrix<f64, 3, ARM_DOF>;
pub type Vec6 = SVector<f64, 6>;

/// Gains and ranges of one OSC_POSE controller (robosuite's `OperationalSpaceController`).
#[derive(Debug, Clone, PartialEq)]
pub struct OscConfig {
    /// Stiffness per axis (x, y, z, rx, ry, rz); BASIC: 150.
    pub kp: [f64; 6],
    /// Damping per axis, `2 sqrt(kp) damping_ratio`.
    pub kd: [f64; 6],
    pub input_min: [f64; 6],
    pub input_max: [f64; 6],
    /// BASIC: 0.05 m and 0.5 rad.
    pub output_min: [f64; 6],
    pub output_max: [f64; 6],
    /// Proportional gain of the nullspace posture term (`control_utils.nullspace_torques`).
    pub nullspace_kp: f64,
}

impl Default for OscConfig {
    fn default() -> Self {
        let kp = [150.0; 6];
        OscConfig {
            kp,
            kd: kp.map(|k| 2.0 * k.sqrt()),
            input_min: [-1.0; 6],
            input_max: [1.0; 6],
            output_min: [-0.05, -0.05, -0.05, -0.5, -0.5, -0.5],
            output_max: [0.05, 0.05, 0.05, 0.5, 0.5, 0.5],
            nullspace_kp: 10.0,
        }
    }
}

impl OscConfig {
    /// `Controller.scale_action`: clip to the input range, then map onto the output range.
    pub fn scale_action(&self, action: &[f64; 6]) -> [f64; 6] {
        let mut out = [0.0; 6];
        for i in 0..6 {
            let scale = (self.output_max[i] - self.output_min[i]).abs() / (self.input_max[i] - self.input_min[i]).abs();
            let out_mid = (self.output_max[i] + self.output_min[i]) / 2.0;
            let in_mid = (self.input_max[i] + self.input_min[i]) / 2.0;
            let a = action[i].clamp(self.input_min[i], self.input_max[i]);
            out[i] = (a - in_mid) * scale + out_mid;
        }
        out
    }
}

/// What the controller reads from MuJoCo after `mj_step1` (robosuite's `Controller.update`
/// plus the composite controller's origin): the end-effector site, the arm's base site
/// ("robot0_right_center"), Jacobians restricted to the arm's dofs, joint state, the
/// arm block of the mass matrix and the bias forces.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmState {
    pub ref_pos: Vector3<f64>,
    pub ref_ori: Matrix3<f64>,
    pub ref_pos_vel: Vector3<f64>,
    pub ref_ori_vel: Vector3<f64>,
    pub origin_pos: Vector3<f64>,
    pub origin_ori: Matrix3<f64>,
    pub origin_pos_vel: Vector3<f64>,
    pub origin_ori_vel: Vector3<f64>,
    pub j_pos: Jac,
    pub j_ori: Jac,
    pub mass: Mat7,
    pub joint_pos: Vec7,
    pub joint_vel: Vec7,
    /// `qfrc_bias` of the arm dofs (robosuite's `torque_compensation`).
    pub bias: Vec7,
}

impl ArmState {
    /// Values in [`ArmState::overlay_cached`]'s flat layout.
    pub const CACHED_LEN: usize = 3 + 9 + 3 + 3 + 21 + 21 + 49 + 7 + 7;

    /// Replaces what robosuite's `Controller.update` caches (end-effector pose, velocity
    /// and Jacobians, mass matrix, joint state) by `flat`: ref_pos (3), ref_ori (3x3
    /// row-major), ref_pos_vel, ref_ori_vel, J_pos (3x7 row-major), J_ori, mass (7x7
    /// row-major), joint_pos, joint_vel. Origin and bias forces stay (robosuite reads them
    /// afresh on every call).
    pub fn overlay_cached(&mut self, flat: &[f64]) {
        let mut it = flat.iter().copied();
        let mut take = |n: usize| -> Vec<f64> { (&mut it).take(n).collect() };
        self.ref_pos = Vector3::from_column_slice(&take(3));
        self.ref_ori = Matrix3::from_row_slice(&take(9));
        self.ref_pos_vel = Vector3::from_column_slice(&take(3));
        self.ref_ori_vel = Vector3::from_column_slice(&take(3));
        self.j_pos = Jac::from_row_slice(&take(21));
        self.j_ori = Jac::from_row_slice(&take(21));
        self.mass = Mat7::from_row_slice(&take(49));
        self.joint_pos = Vec7::from_column_slice(&take(7));
        self.joint_vel = Vec7::from_column_slice(&take(7));
    }
}

/// The OSC goal in the base (origin) frame, as robosuite stores it (`goal_pos`, `goal_ori`).
#[derive(Debug, Clone, PartialEq)]
pub struct Goal {
    pub pos: Vector3<f64>,
    pub ori: Matrix3<f64>,
}

/// `transform_utils.quat2mat(axisangle2quat(v))` as robosuite runs it (numba-compiled),
/// including its float32 arithmetic: the quaternion is cast to float32, its norm is the
/// float32 products summed in float64 (the BLAS `sdot` numba calls here), the scaling is
/// done in float64 and rounded, the diagonal is `1.0 - a - b` in float64 and the
/// off-diagonal `a +- b` in float32. Checked bit for bit against robosuite on 3000
/// random rotations on x86-64; another BLAS may round the norm differently (one float32
/// ulp, ~1e-8 in the goal).
pub fn axis_angle_matrix(v: &[f64; 3]) -> Matrix3<f64> {
    let angle = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    // math.isclose(angle, 0.0) with its default tolerances is true only for 0 itself.
    let quat_wxyz: [f64; 4] = if angle == 0.0 {
        [1.0, 0.0, 0.0, 0.0]
    } else {
        let s = (angle / 2.0).sin();
        [(angle / 2.0).cos(), v[0] / angle * s, v[1] / angle * s, v[2] / angle * s]
    };
    let mut q = quat_wxyz.map(|x| x as f32);
    let n = q.iter().fold(0.0f64, |acc, x| acc + (x * x) as f64) as f32;
    if (n as f64) < f64::EPSILON * 4.0 {
        return Matrix3::identity();
    }
    // numba: float32 array *= float64 scalar multiplies in float64, then rounds.
    let s = (2.0 / n as f64).sqrt();
    for x in q.iter_mut() {
        *x = (*x as f64 * s) as f32;
    }
    let q2 = |i: usize, j: usize| q[i] * q[j];
    let diag = |a: f32, b: f32| 1.0 - a as f64 - b as f64;
    Matrix3::new(
        diag(q2(2, 2), q2(3, 3)),
        (q2(1, 2) - q2(3, 0)) as f64,
        (q2(1, 3) + q2(2, 0)) as f64,
        (q2(1, 2) + q2(3, 0)) as f64,
        diag(q2(1, 1), q2(3, 3)),
        (q2(2, 3) - q2(1, 0)) as f64,
        (q2(1, 3) - q2(2, 0)) as f64,
        (q2(2, 3) + q2(1, 0)) as f64,
        diag(q2(1, 1), q2(2, 2)),
    )
}

/// `control_utils.orientation_error(desired, current)`: half the sum of the column cross
/// products, the small-angle rotation vector taking `current` to `desired`.
pub fn orientation_error(desired: &Matrix3<f64>, current: &Matrix3<f64>) -> Vector3<f64> {
    let mut e = Vector3::zeros();
    for c in 0..3 {
        e += current.column(c).cross(&desired.column(c));
    }
    0.5 * e
}

/// `OperationalSpaceController.set_goal` for a delta action in "achieved" mode with the
/// base input frame: the new goal is the current end-effector pose in the base frame
/// moved by the scaled delta (position added, rotation left-multiplied).
pub fn delta_goal(cfg: &OscConfig, s: &ArmState, action: &[f64; 6]) -> Goal {
    let scaled = cfg.scale_action(action);
    let rt = s.origin_ori.transpose();
    // world_to_origin_frame: (pose_inv(origin) @ [I p; 0 1]) translation = R^T p + (-R^T o).
    let pos = rt * s.ref_pos + (-(rt * s.origin_pos)) + Vector3::new(scaled[0], scaled[1], scaled[2]);
    let ee_in_base = rt * s.ref_ori;
    let ori = axis_angle_matrix(&[scaled[3], scaled[4], scaled[5]]) * ee_in_base;
    Goal { pos, ori }
}

/// `OperationalSpaceController.run_controller` (uncoupled, no interpolator): the arm
/// torques before clipping to the actuator ranges.
pub fn torques(cfg: &OscConfig, s: &ArmState, goal: &Goal, initial_joint: &Vec7) -> Vec7 {
    let desired_pos = s.origin_pos + s.origin_ori * goal.pos;
    let desired_ori = s.origin_ori * goal.ori;
    let ori_error = orientation_error(&desired_ori, &s.ref_ori);
    let pos_error = desired_pos - s.ref_pos;
    let vel_pos_error = -(s.ref_pos_vel - s.origin_pos_vel);
    let vel_ori_error = -(s.ref_ori_vel - s.origin_ori_vel);
    let kp = |i: usize| cfg.kp[i];
    let kd = |i: usize| cfg.kd[i];
    let force = Vector3::from_fn(|i, _| pos_error[i] * kp(i) + vel_pos_error[i] * kd(i));
    let torque = Vector3::from_fn(|i, _| ori_error[i] * kp(i + 3) + vel_ori_error[i] * kd(i + 3));

    let m_inv = inverse(&s.mass);
    let mut j_full = SMatrix::<f64, 6, ARM_DOF>::zeros();
    j_full.fixed_rows_mut::<3>(0).copy_from(&s.j_pos);
    j_full.fixed_rows_mut::<3>(3).copy_from(&s.j_ori);
    // control_utils.opspace_matrices: lambda = pinv(J M^-1 J^T) per block and in full.
    let lambda_full = pinv(&(j_full * m_inv * j_full.transpose()));
    let lambda_pos = pinv(&(s.j_pos * m_inv * s.j_pos.transpose()));
    let lambda_ori = pinv(&(s.j_ori * m_inv * s.j_ori.transpose()));
    let jbar = m_inv * j_full.transpose() * lambda_full;
    let nullspace = Mat7::identity() - jbar * j_full;

    let mut wrench = Vec6::zeros();
    wrench.fixed_rows_mut::<3>(0).copy_from(&(lambda_pos * force));
    wrench.fixed_rows_mut::<3>(3).copy_from(&(lambda_ori * torque));
    let kv = cfg.nullspace_kp.sqrt() * 2.0;
    let posture = s.mass * ((initial_joint - s.joint_pos) * cfg.nullspace_kp - s.joint_vel * kv);
    j_full.transpose() * wrench + s.bias + nullspace.transpose() * posture
}

/// The inverse of the (positive definite) arm mass matrix, as `np.linalg.inv` up to rounding:
/// Cholesky, falling back to LU.
fn inverse(m: &Mat7) -> Mat7 {
    match m.cholesky() {
        Some(c) => c.inverse(),
        None => m.try_inverse().unwrap_or_else(|| pinv(m)),
    }
}

/// `np.linalg.pinv` of a symmetric positive semi-definite matrix (the inverse operational
/// space inertias): the Cholesky inverse, which equals the pseudo-inverse to rounding
/// whenever the matrix is positive definite (3x faster than the SVD); at a singularity,
/// the SVD with numpy's cut-off (singular values below 1e-15 of the largest dropped).
fn pinv<const N: usize>(a: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    if let Some(c) = a.cholesky() {
        return c.inverse();
    }
    let svd = DMatrix::from_column_slice(N, N, a.as_slice()).svd(true, true);
    let cutoff = 1e-15 * svd.singular_values.max();
    match svd.pseudo_inverse(cutoff) {
        Ok(p) => SMatrix::from_column_slice(p.as_slice()),
        Err(_) => SMatrix::zeros(),
    }
}

/// robosuite's Panda gripper: `PandaGripper.format_action` integrates the sign of the
/// command into `current_action` (0.2 per policy step, both fingers opposite, clipped to
/// [-1, 1]); `SimpleGripController` maps it onto the actuators' control range.
#[derive(Debug, Clone, PartialEq)]
pub struct GripperConfig {
    /// Per finger: the sign the command moves `current_action` by (Panda: -1, +1).
    pub signs: [f64; 2],
    pub speed: f64,
    /// The two gripper actuators' control ranges (low, high).
    pub ctrl_range: [[f64; 2]; 2],
}

impl GripperConfig {
    /// `format_action`: the new `current_action` after one command.
    pub fn step(&self, current: &[f64; 2], command: f64) -> [f64; 2] {
        let sign = if command > 0.0 {
            1.0
        } else if command < 0.0 {
            -1.0
        } else {
            0.0
        };
        [0, 1].map(|i| (current[i] + self.signs[i] * self.speed * sign).clamp(-1.0, 1.0))
    }

    /// `SimpleGripController.run_controller` with action scaling: bias + weight * action.
    pub fn ctrl(&self, current: &[f64; 2]) -> [f64; 2] {
        [0, 1].map(|i| {
            let [lo, hi] = self.ctrl_range[i];
            let a = current[i].clamp(-1.0, 1.0);
            0.5 * (hi + lo) + 0.5 * (hi - lo) * a
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    fn rot(v: [f64; 3]) -> Matrix3<f64> {
        Rotation3::from_scaled_axis(Vector3::from(v)).into_inner()
    }

    fn state() -> ArmState {
        // A well-conditioned arm: random-looking Jacobians of full row rank, SPD mass.
        let j_pos = Jac::from_fn(|i, j| ((i * 7 + j) as f64 * 0.37).sin() * 0.5 + if i == j { 1.0 } else { 0.0 });
        let j_ori = Jac::from_fn(|i, j| ((i * 5 + j) as f64 * 0.71).cos() * 0.4 + if i + 3 == j { 1.0 } else { 0.0 });
        let a = Mat7::from_fn(|i, j| ((i * 3 + j * 2) as f64 * 0.29).sin() * 0.3);
        ArmState {
            ref_pos: Vector3::new(0.1, -0.2, 1.0),
            ref_ori: rot([0.1, 2.9, 0.2]),
            ref_pos_vel: Vector3::new(0.01, 0.0, -0.02),
            ref_ori_vel: Vector3::new(0.0, 0.03, 0.0),
            origin_pos: Vector3::new(-0.56, 0.0, 0.912),
            origin_ori: rot([0.0, 0.0, 0.3]),
            origin_pos_vel: Vector3::zeros(),
            origin_ori_vel: Vector3::zeros(),
            j_pos,
            j_ori,
            mass: a * a.transpose() + Mat7::identity(),
            joint_pos: Vec7::from_fn(|i, _| 0.1 * i as f64),
            joint_vel: Vec7::from_fn(|i, _| 0.01 * i as f64),
            bias: Vec7::from_fn(|i, _| 0.5 - 0.1 * i as f64),
        }
    }

    #[test]
    fn axis_angle_matrix_is_a_rotation_close_to_the_exact_one() {
        for v in [[0.0, 0.0, 0.0], [0.3, -0.2, 0.1], [0.0, 0.0, 0.5], [-0.5, 0.5, 0.5]] {
            let r = axis_angle_matrix(&v);
            // float32 rounding: close to the exact rotation, not equal.
            assert!((r - rot(v)).abs().max() < 1e-6, "{v:?}");
            assert!((r.transpose() * r - Matrix3::identity()).abs().max() < 1e-6);
        }
        assert_eq!(axis_angle_matrix(&[0.0; 3]), Matrix3::identity());
    }

    #[test]
    fn orientation_error_is_the_small_rotation_vector() {
        let cur = rot([0.2, -0.4, 1.0]);
        let w = Vector3::new(1e-4, -2e-4, 3e-4);
        let desired = rot(w.into()) * cur;
        let e = orientation_error(&desired, &cur);
        assert!((e - w).norm() < 1e-10, "{e} vs {w}");
    }

    #[test]
    fn zero_action_keeps_the_current_pose_as_goal() {
        let s = state();
        let g = delta_goal(&OscConfig::default(), &s, &[0.0; 6]);
        let world = s.origin_pos + s.origin_ori * g.pos;
        assert!((world - s.ref_pos).norm() < 1e-14);
        assert!((s.origin_ori * g.ori - s.ref_ori).abs().max() < 1e-14);
    }

    #[test]
    fn actions_are_clipped_and_scaled_to_5cm_and_half_a_radian() {
        let cfg = OscConfig::default();
        assert_eq!(cfg.scale_action(&[2.0, -1.0, 0.5, 3.0, 0.0, -0.2]), [0.05, -0.05, 0.025, 0.5, 0.0, -0.1]);
        let s = state();
        let g = delta_goal(&cfg, &s, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let moved = s.origin_ori * g.pos + s.origin_pos - s.ref_pos;
        // The delta is in the base frame: 5 cm along the base x axis.
        assert!((moved - s.origin_ori * Vector3::new(0.05, 0.0, 0.0)).norm() < 1e-14);
    }

    #[test]
    fn torques_match_the_operational_space_formula() {
        let cfg = OscConfig::default();
        let s = state();
        let init = Vec7::from_fn(|i, _| 0.05 * i as f64);
        let g = delta_goal(&cfg, &s, &[0.3, -0.5, 0.2, 0.1, 0.0, -0.4]);
        let tau = torques(&cfg, &s, &g, &init);
        // Reference with plain inverses (the matrices here are far from singular).
        let mi = s.mass.try_inverse().unwrap();
        let jf = SMatrix::<f64, 6, 7>::from_fn(|i, j| if i < 3 { s.j_pos[(i, j)] } else { s.j_ori[(i - 3, j)] });
        let lp = (s.j_pos * mi * s.j_pos.transpose()).try_inverse().unwrap();
        let lo = (s.j_ori * mi * s.j_ori.transpose()).try_inverse().unwrap();
        let lf = (jf * mi * jf.transpose()).try_inverse().unwrap();
        let pe = s.origin_pos + s.origin_ori * g.pos - s.ref_pos;
        let oe = orientation_error(&(s.origin_ori * g.ori), &s.ref_ori);
        let f = pe * 150.0 - s.ref_pos_vel * cfg.kd[0];
        let t = oe * 150.0 - s.ref_ori_vel * cfg.kd[3];
        let w = Vec6::from_fn(|i, _| if i < 3 { (lp * f)[i] } else { (lo * t)[i - 3] });
        let ns = Mat7::identity() - mi * jf.transpose() * lf * jf;
        let post = s.mass * ((init - s.joint_pos) * 10.0 - s.joint_vel * (2.0 * 10f64.sqrt()));
        let want = jf.transpose() * w + s.bias + ns.transpose() * post;
        assert!((tau - want).abs().max() < 1e-9 * want.abs().max(), "{tau} vs {want}");
    }

    #[test]
    fn nullspace_term_does_not_move_the_end_effector() {
        // With the goal at the current pose and no velocity, the task-space acceleration
        // J M^-1 (tau - bias) is zero: only the posture term acts, inside the nullspace.
        let cfg = OscConfig::default();
        let mut s = state();
        s.ref_pos_vel = Vector3::zeros();
        s.ref_ori_vel = Vector3::zeros();
        s.joint_vel = Vec7::zeros();
        let g = delta_goal(&cfg, &s, &[0.0; 6]);
        let tau = torques(&cfg, &s, &g, &Vec7::from_element(0.7));
        let jf = SMatrix::<f64, 6, 7>::from_fn(|i, j| if i < 3 { s.j_pos[(i, j)] } else { s.j_ori[(i - 3, j)] });
        let acc = jf * s.mass.try_inverse().unwrap() * (tau - s.bias);
        assert!(acc.abs().max() < 1e-9, "{acc}");
        assert!((tau - s.bias).abs().max() > 1e-3, "posture term should act");
    }

    #[test]
    fn pinv_is_the_inverse_when_definite_and_drops_null_directions_when_singular() {
        let a = Matrix3::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0);
        assert!((pinv(&a) * a - Matrix3::identity()).abs().max() < 1e-14);
        // Rank 1: v v^T has pseudo-inverse v v^T / |v|^4.
        let v = Vector3::new(1.0, 2.0, 2.0);
        let s = v * v.transpose();
        assert!((pinv(&s) - s / 81.0).abs().max() < 1e-12);
    }

    #[test]
    fn gripper_integrates_the_command_sign_and_maps_to_the_ctrl_range() {
        let g = GripperConfig { signs: [-1.0, 1.0], speed: 0.2, ctrl_range: [[-0.02, 0.04], [-0.04, 0.02]] };
        let mut cur = [0.0, 0.0];
        for _ in 0..7 {
            cur = g.step(&cur, 0.3);
        }
        assert_eq!(cur, [-1.0, 1.0]);
        assert_eq!(g.step(&cur, 0.0), cur);
        let close = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-15 && (a[1] - b[1]).abs() < 1e-15;
        assert!(close(g.ctrl(&cur), [-0.02, 0.02]), "{:?}", g.ctrl(&cur));
        assert!(close(g.ctrl(&[1.0, -1.0]), [0.04, -0.04]));
        assert!(close(g.ctrl(&[0.0, 0.0]), [0.01, -0.01]));
    }
}
