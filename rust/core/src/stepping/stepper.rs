//! One robosuite control step (20 Hz) as 25 physics substeps run natively: per substep
//! `mj_step1`, the OSC_POSE and gripper controllers on the state it computed, the
//! actuator commands written into `ctrl`, `mj_step2` — the order of robosuite's
//! `MujocoEnv.step` with `lite_physics=True`.

use super::mujoco::MujocoLib;
use super::osc::{self, ArmState, Goal, GripperConfig, Jac, Mat7, OscConfig, Vec7, ARM_DOF};
use crate::error::check_finite;
use crate::{Error, Result};
use nalgebra::{Matrix3, Vector3};
use std::ffi::c_void;

/// Model sizes and the indices of the controlled robot, from robosuite's references.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub nq: usize,
    pub nv: usize,
    pub nu: usize,
    pub nsite: usize,
    /// Number of non-zeros of the sparse inertia `qM` (`mjModel.nM`).
    pub nm: usize,
    pub qpos_index: [usize; ARM_DOF],
    pub qvel_index: [usize; ARM_DOF],
    pub arm_actuators: [usize; ARM_DOF],
    pub gripper_actuators: [usize; 2],
    /// Control range (low, high) of each arm actuator.
    pub arm_ctrl_range: [[f64; 2]; ARM_DOF],
    /// The end-effector site the controller tracks ("gripper0_right_grip_site").
    pub eef_site: usize,
    /// The arm's base site, origin of the controller frame ("robot0_right_center").
    pub base_site: usize,
}

impl Layout {
    /// Every index inside the model, actuators distinct, ranges ordered.
    pub fn validate(&self) -> Result<()> {
        let within = |what: &str, ids: &[usize], n: usize| match ids.iter().find(|&&i| i >= n) {
            Some(i) => Err(Error::config(format!("{what} index {i} is outside the model (size {n})"))),
            None => Ok(()),
        };
        within("qpos", &self.qpos_index, self.nq)?;
        within("qvel", &self.qvel_index, self.nv)?;
        let acts: Vec<usize> = self.arm_actuators.iter().chain(&self.gripper_actuators).copied().collect();
        within("actuator", &acts, self.nu)?;
        within("site", &[self.eef_site, self.base_site], self.nsite)?;
        let mut sorted = acts.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if sorted.len() != acts.len() {
            return Err(Error::config(format!("actuator indices must be distinct, got {acts:?}")));
        }
        for (i, [lo, hi]) in self.arm_ctrl_range.iter().enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(Error::config(format!("arm actuator {i}: bad control range [{lo}, {hi}]")));
            }
        }
        Ok(())
    }
}

/// Raw pointers to the `mjData` arrays the step reads and writes (lengths in [`Layout`]).
#[derive(Debug, Clone, Copy)]
pub struct DataArrays {
    pub qpos: *const f64,
    pub qvel: *const f64,
    pub ctrl: *mut f64,
    pub qfrc_bias: *const f64,
    pub site_xpos: *const f64,
    pub site_xmat: *const f64,
    pub qm: *const f64,
}

/// The native control step of one robosuite Panda env.
pub struct NativeStepper {
    lib: MujocoLib,
    model: *const c_void,
    data: *mut c_void,
    arrays: DataArrays,
    layout: Layout,
    osc: OscConfig,
    gripper: GripperConfig,
    jacp: Vec<f64>,
    jacr: Vec<f64>,
    full_m: Vec<f64>,
    action: Option<[f64; 7]>,
    initial_joint: Vec7,
    gripper_action: [f64; 2],
    policy_step: bool,
    cached: Option<Vec<f64>>,
    goal: Option<Goal>,
    torques: Vec7,
}

impl NativeStepper {
    /// # Safety
    /// `model` and `data` must be a live `mjModel` / `mjData` pair of `lib`'s MuJoCo with
    /// the sizes in `layout`, `arrays` must point into that `mjData` with those sizes, and
    /// all must outlive the stepper without being reallocated.
    pub unsafe fn new(
        lib: MujocoLib,
        model: *const c_void,
        data: *mut c_void,
        arrays: DataArrays,
        layout: Layout,
        osc: OscConfig,
        gripper: GripperConfig,
    ) -> Result<Self> {
        layout.validate()?;
        if model.is_null() || data.is_null() {
            return Err(Error::config("mjModel / mjData pointer is null"));
        }
        let nv = layout.nv;
        Ok(NativeStepper {
            lib,
            model,
            data,
            arrays,
            layout,
            osc,
            gripper,
            jacp: vec![0.0; 3 * nv],
            jacr: vec![0.0; 3 * nv],
            full_m: vec![0.0; nv * nv],
            action: None,
            initial_joint: Vec7::zeros(),
            gripper_action: [0.0; 2],
            policy_step: false,
            cached: None,
            goal: None,
            torques: Vec7::zeros(),
        })
    }

    /// `mj_version()` of the library in use.
    pub fn mujoco_version(&self) -> i32 {
        self.lib.version
    }

    /// Starts a control step with `action` (7-D; the first substep sets the goal as
    /// robosuite's `policy_step` does). `initial_joint` is the controller's nullspace
    /// posture and `gripper_action` the gripper's `current_action` before this step.
    /// `cached` ([`ArmState::overlay_cached`] layout) is the controller's state when
    /// robosuite will not refresh it on the first substep (`new_update` false, as after a
    /// reset): that substep then computes from it, as robosuite does.
    pub fn set_action(
        &mut self,
        action: &[f64; 7],
        initial_joint: &[f64; ARM_DOF],
        gripper_action: &[f64; 2],
        cached: Option<Vec<f64>>,
    ) -> Result<()> {
        check_finite("action", action)?;
        check_finite("initial joint configuration", initial_joint)?;
        check_finite("gripper current_action", gripper_action)?;
        if let Some(c) = &cached {
            if c.len() != ArmState::CACHED_LEN {
                return Err(Error::shape("cached controller state", format!("({})", ArmState::CACHED_LEN), format!("({})", c.len())));
            }
            check_finite("cached controller state", c)?;
        }
        self.action = Some(*action);
        self.initial_joint = Vec7::from_column_slice(initial_joint);
        self.gripper_action = *gripper_action;
        self.policy_step = true;
        self.cached = cached;
        Ok(())
    }

    /// Runs `n` physics substeps of the current control step.
    ///
    /// A MuJoCo error (`mju_error`) stops the step with [`Error::Simulation`] carrying
    /// MuJoCo's message; the `mjData` is then mid-step and only a reset makes it usable,
    /// so the control step is dropped: the next one starts with [`Self::set_action`].
    pub fn substeps(&mut self, n: usize) -> Result<()> {
        let action = self.action.ok_or_else(|| Error::config("substeps before set_action"))?;
        let run = self.run(&action, n);
        if run.is_err() {
            self.action = None;
        }
        run
    }

    fn run(&mut self, action: &[f64; 7], n: usize) -> Result<()> {
        for _ in 0..n {
            // SAFETY: the pointers are valid by the contract of `new`.
            unsafe { self.lib.step1(self.model, self.data)? };
            let mut s = self.read_state()?;
            if let Some(c) = self.cached.take() {
                s.overlay_cached(&c);
            }
            if self.policy_step {
                let arm: [f64; 6] = action[..6].try_into().expect("6 of 7");
                self.goal = Some(osc::delta_goal(&self.osc, &s, &arm));
                self.gripper_action = self.gripper.step(&self.gripper_action, action[6]);
                self.policy_step = false;
            }
            let goal = self.goal.as_ref().expect("set on the policy step");
            self.torques = osc::torques(&self.osc, &s, goal, &self.initial_joint);
            let grip = self.gripper.ctrl(&self.gripper_action);
            // SAFETY: ctrl has nu entries and every actuator index is < nu (validated).
            let ctrl = unsafe { std::slice::from_raw_parts_mut(self.arrays.ctrl, self.layout.nu) };
            for (i, &a) in self.layout.arm_actuators.iter().enumerate() {
                let [lo, hi] = self.layout.arm_ctrl_range[i];
                ctrl[a] = self.torques[i].clamp(lo, hi);
            }
            for (i, &a) in self.layout.gripper_actuators.iter().enumerate() {
                let [lo, hi] = self.gripper.ctrl_range[i];
                ctrl[a] = grip[i].clamp(lo, hi);
            }
            unsafe { self.lib.step2(self.model, self.data)? };
        }
        Ok(())
    }

    /// The goal set by the last policy step (base frame), for robosuite's controller.
    pub fn goal(&self) -> Option<&Goal> {
        self.goal.as_ref()
    }

    /// The unclipped arm torques of the last substep (robosuite's `controller.torques`).
    pub fn torques(&self) -> &Vec7 {
        &self.torques
    }

    /// The gripper's `current_action` after the last policy step.
    pub fn gripper_action(&self) -> [f64; 2] {
        self.gripper_action
    }

    /// What `Controller.update` and the composite controller read after `mj_step1`.
    fn read_state(&mut self) -> Result<ArmState> {
        let l = &self.layout;
        // SAFETY: lengths from the validated layout, by the contract of `new`.
        let (qpos, qvel, bias, xpos, xmat) = unsafe {
            (
                std::slice::from_raw_parts(self.arrays.qpos, l.nq),
                std::slice::from_raw_parts(self.arrays.qvel, l.nv),
                std::slice::from_raw_parts(self.arrays.qfrc_bias, l.nv),
                std::slice::from_raw_parts(self.arrays.site_xpos, 3 * l.nsite),
                std::slice::from_raw_parts(self.arrays.site_xmat, 9 * l.nsite),
            )
        };
        let pos = |site: usize| Vector3::new(xpos[3 * site], xpos[3 * site + 1], xpos[3 * site + 2]);
        let mat = |site: usize| Matrix3::from_row_slice(&xmat[9 * site..9 * site + 9]);
        let (eef, base) = (l.eef_site, l.base_site);
        let (origin_pos_vel, origin_ori_vel, _, _) = self.site_jacobian(base, qvel)?;
        let (ref_pos_vel, ref_ori_vel, j_pos, j_ori) = self.site_jacobian(eef, qvel)?;
        let l = &self.layout;
        unsafe { self.lib.full_m(self.model, self.full_m.as_mut_ptr(), self.arrays.qm)? };
        let nv = l.nv;
        let mass = Mat7::from_fn(|i, j| self.full_m[l.qvel_index[i] * nv + l.qvel_index[j]]);
        Ok(ArmState {
            ref_pos: pos(l.eef_site),
            ref_ori: mat(l.eef_site),
            ref_pos_vel,
            ref_ori_vel,
            origin_pos: pos(l.base_site),
            origin_ori: mat(l.base_site),
            origin_pos_vel,
            origin_ori_vel,
            j_pos,
            j_ori,
            mass,
            joint_pos: Vec7::from_fn(|i, _| qpos[l.qpos_index[i]]),
            joint_vel: Vec7::from_fn(|i, _| qvel[l.qvel_index[i]]),
            bias: Vec7::from_fn(|i, _| bias[l.qvel_index[i]]),
        })
    }

    /// `mj_jacSite` of `site`: its linear and angular velocity (J qdot over all dofs, as
    /// robosuite's `get_site_xvelp/xvelr`) and both Jacobians restricted to the arm.
    fn site_jacobian(&mut self, site: usize, qvel: &[f64]) -> Result<(Vector3<f64>, Vector3<f64>, Jac, Jac)> {
        let site_id = site as i32;
        unsafe {
            self.lib.jac_site(self.model, self.data, self.jacp.as_mut_ptr(), self.jacr.as_mut_ptr(), site_id)?;
        }
        let nv = self.layout.nv;
        let dot = |j: &[f64], r: usize| (0..nv).fold(0.0, |acc, k| acc + j[r * nv + k] * qvel[k]);
        let vp = Vector3::from_fn(|r, _| dot(&self.jacp, r));
        let vr = Vector3::from_fn(|r, _| dot(&self.jacr, r));
        let idx = &self.layout.qvel_index;
        let jp = Jac::from_fn(|r, c| self.jacp[r * nv + idx[c]]);
        let jr = Jac::from_fn(|r, c| self.jacr[r * nv + idx[c]]);
        Ok((vp, vr, jp, jr))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Layout {
        Layout {
            nq: 16,
            nv: 15,
            nu: 9,
            nsite: 10,
            nm: 60,
            qpos_index: [0, 1, 2, 3, 4, 5, 6],
            qvel_index: [0, 1, 2, 3, 4, 5, 6],
            arm_actuators: [0, 1, 2, 3, 4, 5, 6],
            gripper_actuators: [7, 8],
            arm_ctrl_range: [[-80.0, 80.0]; 7],
            eef_site: 3,
            base_site: 1,
        }
    }

    #[test]
    fn a_valid_layout_passes() {
        layout().validate().unwrap();
    }

    #[test]
    fn out_of_range_or_repeated_indices_are_config_errors() {
        let mut l = layout();
        l.qvel_index[6] = 15;
        assert!(matches!(l.validate(), Err(Error::Config(m)) if m.contains("qvel index 15")));
        let mut l = layout();
        l.gripper_actuators = [6, 8];
        assert!(matches!(l.validate(), Err(Error::Config(m)) if m.contains("distinct")));
        let mut l = layout();
        l.eef_site = 10;
        assert!(matches!(l.validate(), Err(Error::Config(m)) if m.contains("site index 10")));
        let mut l = layout();
        l.arm_ctrl_range[2] = [1.0, -1.0];
        assert!(matches!(l.validate(), Err(Error::Config(m)) if m.contains("control range")));
    }
}
