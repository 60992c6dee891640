//! Native stepping of the suites' robosuite envs: robosuite's OSC_POSE and gripper
//! controllers ([`osc`]) and the 25-substep control loop ([`stepper`]) driving the same
//! MuJoCo instance through the C functions of the library the Python package loaded
//! ([`mujoco`]).

pub mod mujoco;
pub mod osc;
pub mod stepper;

pub use mujoco::MujocoLib;
pub use osc::{GripperConfig, OscConfig};
pub use stepper::{DataArrays, Layout, NativeStepper};
