//! `NativeStepper`: the core's native control step bound to one `mujoco.MjModel` /
//! `mujoco.MjData` pair. Every pointer handed to the core is taken here from objects
//! checked to be of those types (and to belong together), with array sizes checked
//! against the model, so no argument from Python reaches unchecked memory.

use crate::convert::to_array;
use crate::errors::{py_error, IntoPyResult};
use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use prigo_core::stepping::{DataArrays, GripperConfig, Layout, MujocoLib, NativeStepper, OscConfig};
use prigo_core::Error;
use pyo3::prelude::*;
use std::ffi::c_void;
use std::path::PathBuf;

/// The library file the `mujoco` package loaded: `libmujoco*` next to its `__init__.py`.
fn mujoco_library(py: Python<'_>, mujoco: &Bound<'_, PyModule>) -> PyResult<PathBuf> {
    let init: PathBuf = mujoco.getattr("__file__")?.extract()?;
    let dir = init.parent().map(PathBuf::from).unwrap_or_default();
    let version: String = mujoco.getattr("__version__")?.extract()?;
    let entries = std::fs::read_dir(&dir).map_err(|e| py_error(py, "SimulationError", format!("{}: {e}", dir.display())))?;
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            name.starts_with("libmujoco") && name.contains(&version) && (name.contains(".so") || name.ends_with(".dylib"))
        })
        .collect();
    found.sort();
    found.pop().ok_or_else(|| {
        py_error(py, "SimulationError", format!("no libmujoco for mujoco {version} in {}", dir.display()))
    })
}

/// A C-contiguous float64 array attribute of `data` with exactly `len` entries.
fn array_ptr(py: Python<'_>, data: &Bound<'_, PyAny>, name: &str, len: usize) -> PyResult<*mut f64> {
    let attr = data.getattr(name)?;
    let arr = attr
        .cast::<PyArrayDyn<f64>>()
        .map_err(|_| py_error(py, "SimulationError", format!("MjData.{name} is not a float64 array")))?;
    if !arr.is_c_contiguous() || arr.len() != len {
        return Err(py_error(
            py,
            "SimulationError",
            format!("MjData.{name}: expected {len} contiguous values, got shape {:?}", arr.shape()),
        ));
    }
    Ok(arr.data())
}

fn fixed<const N: usize>(py: Python<'_>, what: &str, v: Vec<f64>) -> PyResult<[f64; N]> {
    let n = v.len();
    v.try_into().map_err(|_| py_error(py, "ShapeError", format!("{what}: expected {N} values, got {n}")))
}

fn fixed_idx<const N: usize>(py: Python<'_>, what: &str, v: Vec<usize>) -> PyResult<[usize; N]> {
    let n = v.len();
    v.try_into().map_err(|_| py_error(py, "ShapeError", format!("{what}: expected {N} indices, got {n}")))
}

/// robosuite's OSC_POSE + Panda gripper control step, 25 (or any number of) MuJoCo
/// substeps per call in Rust, on the `MjModel` / `MjData` robosuite simulates.
#[pyclass(unsendable, name = "NativeStepper", module = "prigo_harness._core")]
pub struct PyNativeStepper {
    inner: NativeStepper,
    // Keep the MuJoCo objects (and so the memory the stepper points into) alive.
    _model: Py<PyAny>,
    _data: Py<PyAny>,
}

#[pymethods]
impl PyNativeStepper {
    #[new]
    #[pyo3(signature = (model, data, *, qpos_index, qvel_index, arm_actuators, gripper_actuators, eef_site, base_site,
                        kp, kd, input_min, input_max, output_min, output_max, nullspace_kp, gripper_signs, gripper_speed))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: Bound<'_, PyAny>,
        data: Bound<'_, PyAny>,
        qpos_index: Vec<usize>,
        qvel_index: Vec<usize>,
        arm_actuators: Vec<usize>,
        gripper_actuators: Vec<usize>,
        eef_site: usize,
        base_site: usize,
        kp: Vec<f64>,
        kd: Vec<f64>,
        input_min: Vec<f64>,
        input_max: Vec<f64>,
        output_min: Vec<f64>,
        output_max: Vec<f64>,
        nullspace_kp: f64,
        gripper_signs: Vec<f64>,
        gripper_speed: f64,
    ) -> PyResult<Self> {
        let mujoco = py.import("mujoco")?;
        if !model.is_instance(&mujoco.getattr("MjModel")?)? || !data.is_instance(&mujoco.getattr("MjData")?)? {
            return Err(py_error(py, "ConfigError", "NativeStepper needs a mujoco.MjModel and a mujoco.MjData".into()));
        }
        let address = |o: &Bound<'_, PyAny>| -> PyResult<usize> { o.getattr("_address")?.extract() };
        let (m_addr, d_addr) = (address(&model)?, address(&data)?);
        if address(&data.getattr("model")?)? != m_addr {
            return Err(py_error(py, "ConfigError", "this MjData was made for another MjModel".into()));
        }
        let dim = |name: &str| -> PyResult<usize> { model.getattr(name)?.extract() };
        let (nq, nv, nu, nsite, nm) = (dim("nq")?, dim("nv")?, dim("nu")?, dim("nsite")?, dim("nM")?);
        let ranges: Vec<Vec<f64>> = model.getattr("actuator_ctrlrange")?.call_method0("tolist")?.extract()?;
        let range = |i: usize| -> PyResult<[f64; 2]> {
            let r = ranges.get(i).ok_or_else(|| py_error(py, "ConfigError", format!("actuator {i} is outside the model ({nu} actuators)")))?;
            Ok([r[0], r[1]])
        };
        let arm_actuators = fixed_idx::<7>(py, "arm_actuators", arm_actuators)?;
        let gripper_actuators = fixed_idx::<2>(py, "gripper_actuators", gripper_actuators)?;
        let mut arm_ctrl_range = [[0.0; 2]; 7];
        for (i, &a) in arm_actuators.iter().enumerate() {
            arm_ctrl_range[i] = range(a)?;
        }
        let layout = Layout {
            nq,
            nv,
            nu,
            nsite,
            nm,
            qpos_index: fixed_idx::<7>(py, "qpos_index", qpos_index)?,
            qvel_index: fixed_idx::<7>(py, "qvel_index", qvel_index)?,
            arm_actuators,
            gripper_actuators,
            arm_ctrl_range,
            eef_site,
            base_site,
        };
        layout.validate().py_err(py)?;
        let osc = OscConfig {
            kp: fixed::<6>(py, "kp", kp)?,
            kd: fixed::<6>(py, "kd", kd)?,
            input_min: fixed::<6>(py, "input_min", input_min)?,
            input_max: fixed::<6>(py, "input_max", input_max)?,
            output_min: fixed::<6>(py, "output_min", output_min)?,
            output_max: fixed::<6>(py, "output_max", output_max)?,
            nullspace_kp,
        };
        let gripper = GripperConfig {
            signs: fixed::<2>(py, "gripper_signs", gripper_signs)?,
            speed: gripper_speed,
            ctrl_range: [range(gripper_actuators[0])?, range(gripper_actuators[1])?],
        };
        let arrays = DataArrays {
            qpos: array_ptr(py, &data, "qpos", nq)?,
            qvel: array_ptr(py, &data, "qvel", nv)?,
            ctrl: array_ptr(py, &data, "ctrl", nu)?,
            qfrc_bias: array_ptr(py, &data, "qfrc_bias", nv)?,
            site_xpos: array_ptr(py, &data, "site_xpos", 3 * nsite)?,
            site_xmat: array_ptr(py, &data, "site_xmat", 9 * nsite)?,
            qm: array_ptr(py, &data, "qM", nm)?,
        };
        let expected: i32 = mujoco.getattr("mj_version")?.call0()?.extract()?;
        let path = mujoco_library(py, &mujoco)?;
        // SAFETY: `path` is the library of the imported mujoco package (already loaded by
        // it); model and data are that package's objects, checked to belong together,
        // and every array was checked against the model's sizes. Both are kept alive.
        let inner = unsafe {
            let lib = MujocoLib::open(&path, expected).py_err(py)?;
            NativeStepper::new(lib, m_addr as *const c_void, d_addr as *mut c_void, arrays, layout, osc, gripper).py_err(py)?
        };
        Ok(PyNativeStepper { inner, _model: model.unbind(), _data: data.unbind() })
    }

    /// Starts a control step: the 7-D action, the controller's nullspace posture
    /// (`initial_joint`), the gripper's `current_action` before the step and, when
    /// robosuite would not refresh it on the first substep, the controller's cached state
    /// (`cached`, 123 values: ref_pos, ref_ori, ref_pos_vel, ref_ori_vel, J_pos, J_ori,
    /// mass matrix, joint_pos, joint_vel, row-major).
    #[pyo3(signature = (action, initial_joint, gripper_action, cached=None))]
    fn set_action(
        &mut self,
        py: Python<'_>,
        action: Vec<f64>,
        initial_joint: Vec<f64>,
        gripper_action: Vec<f64>,
        cached: Option<Vec<f64>>,
    ) -> PyResult<()> {
        let a = fixed::<7>(py, "action", action)?;
        let q = fixed::<7>(py, "initial_joint", initial_joint)?;
        let g = fixed::<2>(py, "gripper_action", gripper_action)?;
        self.inner.set_action(&a, &q, &g, cached).py_err(py)
    }

    /// Runs `n` physics substeps of the current control step. A MuJoCo error raises
    /// SimulationError with MuJoCo's message (caught in C, see the core's
    /// `stepping::mujoco`); the MjData is then mid-step and needs a reset.
    fn substeps(&mut self, py: Python<'_>, n: usize) -> PyResult<()> {
        self.inner.substeps(n).py_err(py)
    }

    /// The goal of the last policy step in the base frame: (position (3,), rotation (3, 3)).
    fn goal<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let g = self.inner.goal().ok_or(Error::config("no control step has run yet")).py_err(py)?;
        let ori: Vec<f64> = (0..9).map(|k| g.ori[(k / 3, k % 3)]).collect();
        Ok((to_array(py, g.pos.iter().copied().collect(), &[3])?, to_array(py, ori, &[3, 3])?))
    }

    /// The arm torques of the last substep before clipping (7,).
    fn torques<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_array(py, self.inner.torques().iter().copied().collect(), &[7])
    }

    /// The gripper's `current_action` after the last policy step (2,).
    fn gripper_action<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_array(py, self.inner.gripper_action().to_vec(), &[2])
    }

    /// `mj_version()` of the MuJoCo library the stepper calls.
    #[getter]
    fn mujoco_version(&self) -> i32 {
        self.inner.mujoco_version()
    }
}
