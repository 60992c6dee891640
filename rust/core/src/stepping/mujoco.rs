//! The few MuJoCo C functions the native step calls, resolved at run time from the
//! `libmujoco` that the Python `mujoco` package ships (and has already loaded), so the
//! core builds and tests without MuJoCo and drives the very library robosuite uses.

use crate::{Error, Result};
use libloading::Library;
use std::ffi::c_void;
use std::path::Path;

type StepFn = unsafe extern "C" fn(*const c_void, *mut c_void);
type JacSiteFn = unsafe extern "C" fn(*const c_void, *const c_void, *mut f64, *mut f64, i32);
type FullMFn = unsafe extern "C" fn(*const c_void, *mut f64, *const f64);
type VersionFn = unsafe extern "C" fn() -> i32;

/// `mj_step1`, `mj_step2`, `mj_jacSite` and `mj_fullM` of one loaded MuJoCo library.
pub struct MujocoLib {
    // Keeps the library mapped while the function pointers below are used.
    _lib: Library,
    pub step1: StepFn,
    pub step2: StepFn,
    pub jac_site: JacSiteFn,
    pub full_m: FullMFn,
    /// `mj_version()` of the loaded library, e.g. 3008001 for 3.8.1.
    pub version: i32,
}

impl MujocoLib {
    /// Opens the MuJoCo library at `path` and checks that its `mj_version()` is `expected`
    /// (the version the Python package reports), refusing a mismatched build.
    ///
    /// # Safety
    /// `path` must name a MuJoCo shared library: loading runs its initialisers.
    pub unsafe fn open(path: &Path, expected: i32) -> Result<Self> {
        let lib = unsafe { Library::new(path) }
            .map_err(|e| Error::Simulation(format!("cannot load MuJoCo from {}: {e}", path.display())))?;
        let missing = |name: &str, e: libloading::Error| Error::Simulation(format!("{} has no {name} ({e})", path.display()));
        let version: VersionFn = *unsafe { lib.get(b"mj_version\0") }.map_err(|e| missing("mj_version", e))?;
        let version = unsafe { version() };
        if version != expected {
            return Err(Error::Simulation(format!(
                "{} is MuJoCo {version}, the Python package is {expected}: native stepping needs the same build",
                path.display()
            )));
        }
        let step1: StepFn = *unsafe { lib.get(b"mj_step1\0") }.map_err(|e| missing("mj_step1", e))?;
        let step2: StepFn = *unsafe { lib.get(b"mj_step2\0") }.map_err(|e| missing("mj_step2", e))?;
        let jac_site: JacSiteFn = *unsafe { lib.get(b"mj_jacSite\0") }.map_err(|e| missing("mj_jacSite", e))?;
        let full_m: FullMFn = *unsafe { lib.get(b"mj_fullM\0") }.map_err(|e| missing("mj_fullM", e))?;
        Ok(MujocoLib { _lib: lib, step1, step2, jac_site, full_m, version })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_library_is_a_typed_error() {
        let e = unsafe { MujocoLib::open(Path::new("/nonexistent/libmujoco.so"), 3008001) }.err().unwrap();
        assert!(matches!(e, Error::Simulation(ref m) if m.contains("cannot load MuJoCo")), "{e}");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_library_without_mujoco_symbols_is_a_typed_error() {
        // libc is loaded in every process and has no mj_version.
        let e = unsafe { MujocoLib::open(Path::new("libc.so.6"), 3008001) }.err().unwrap();
        assert!(matches!(e, Error::Simulation(ref m) if m.contains("mj_version")), "{e}");
    }
}
