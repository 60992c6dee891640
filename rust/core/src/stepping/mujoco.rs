//! The few MuJoCo C functions the native step calls, resolved at run time from the
//! `libmujoco` that the Python `mujoco` package ships (and has already loaded), so the
//! core builds and tests without MuJoCo and drives the very library robosuite uses.
//!
//! Every call goes through the C shim `guard.c`: MuJoCo's fatal errors (`mju_error`:
//! an arena or stack overflow, an invalid model) call a handler that must not return,
//! and with none installed MuJoCo calls `exit(1)`. The shim installs, per call, the
//! thread-local handler MuJoCo provides for its own Python bindings
//! (`_mjPRIVATE__set_tls_error_fn`, present since 3.3; the bindings use it the same
//! way), which longjmps back into the shim only, never over a Rust frame. An error
//! comes back as [`Error::Simulation`] with MuJoCo's message. The legacy global
//! `mju_user_error` would do the same but is process-wide: it would race with other
//! threads and override a handler the user set. MuJoCo's development branch (after
//! 3.9) replaces the hook with `_mjPRIVATE_setTlsLogHandler` (structured messages): a
//! library without `_mjPRIVATE__set_tls_error_fn` is refused here, as an unguarded
//! native step could end the process (a typed error naming the symbol; stepping
//! "auto" then falls back to robosuite).

use crate::{Error, Result};
use libloading::Library;
use std::ffi::{c_char, c_int, c_void, CStr};
use std::path::Path;

type StepFn = unsafe extern "C" fn(*const c_void, *mut c_void);
type JacSiteFn = unsafe extern "C" fn(*const c_void, *const c_void, *mut f64, *mut f64, c_int);
type FullMFn = unsafe extern "C" fn(*const c_void, *mut f64, *const f64);
type VersionFn = unsafe extern "C" fn() -> c_int;
type MsgFn = Option<unsafe extern "C" fn(*const c_char)>;

/// `prigo_mj_errors` of guard.c: how to read and set MuJoCo's thread-local error handler.
#[repr(C)]
struct ErrorHooks {
    set_tls_error_fn: unsafe extern "C" fn(MsgFn),
    get_tls_error_fn: unsafe extern "C" fn() -> MsgFn,
}

extern "C" {
    fn prigo_mj_step(api: *const ErrorHooks, f: StepFn, m: *const c_void, d: *mut c_void) -> c_int;
    fn prigo_mj_jac_site(
        api: *const ErrorHooks,
        f: JacSiteFn,
        m: *const c_void,
        d: *const c_void,
        jacp: *mut f64,
        jacr: *mut f64,
        site: c_int,
    ) -> c_int;
    fn prigo_mj_full_m(api: *const ErrorHooks, f: FullMFn, m: *const c_void, dst: *mut f64, qm: *const f64) -> c_int;
    fn prigo_mj_error_message() -> *const c_char;
}

/// `mj_step1`, `mj_step2`, `mj_jacSite` and `mj_fullM` of one loaded MuJoCo library,
/// callable only through the guarded methods.
pub struct MujocoLib {
    // Keeps the library mapped while the function pointers below are used.
    _lib: Library,
    hooks: ErrorHooks,
    step1: StepFn,
    step2: StepFn,
    jac_site: JacSiteFn,
    full_m: FullMFn,
    /// `mj_version()` of the loaded library, e.g. 3008001 for 3.8.1.
    pub version: i32,
}

/// The error of a guarded call that returned `rc`.
fn check(rc: c_int) -> Result<()> {
    if rc == 0 {
        return Ok(());
    }
    // SAFETY: the shim's thread-local buffer, NUL-terminated, just written on this thread.
    let msg = unsafe { CStr::from_ptr(prigo_mj_error_message()) }.to_string_lossy();
    Err(mujoco_error(&msg))
}

/// The error MuJoCo's message `msg` becomes. It names no MuJoCo function: the Python
/// bindings' `mujoco.FatalError` does not either, and robosuite stepping raises the same
/// text (`prigo_harness.envs.scene.mujoco_error`).
pub fn mujoco_error(msg: &str) -> Error {
    Error::Simulation(format!("MuJoCo error: {}", msg.trim_end()))
}

impl MujocoLib {
    /// Opens the MuJoCo library at `path` and checks that its `mj_version()` is `expected`
    /// (the version the Python package reports), refusing a mismatched build or one
    /// without the thread-local error handler.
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
        macro_rules! sym {
            ($name:literal) => {
                *unsafe { lib.get(concat!($name, "\0").as_bytes()) }.map_err(|e| missing($name, e))?
            };
        }
        let hooks = ErrorHooks {
            set_tls_error_fn: sym!("_mjPRIVATE__set_tls_error_fn"),
            get_tls_error_fn: sym!("_mjPRIVATE__get_tls_error_fn"),
        };
        let (step1, step2, jac_site, full_m) = (sym!("mj_step1"), sym!("mj_step2"), sym!("mj_jacSite"), sym!("mj_fullM"));
        Ok(MujocoLib { _lib: lib, hooks, step1, step2, jac_site, full_m, version })
    }

    /// `mj_step1(m, d)`.
    ///
    /// # Safety
    /// `m` / `d` must be a live `mjModel` / `mjData` pair of this library.
    pub unsafe fn step1(&self, m: *const c_void, d: *mut c_void) -> Result<()> {
        check(unsafe { prigo_mj_step(&self.hooks, self.step1, m, d) })
    }

    /// `mj_step2(m, d)`.
    ///
    /// # Safety
    /// As [`MujocoLib::step1`].
    pub unsafe fn step2(&self, m: *const c_void, d: *mut c_void) -> Result<()> {
        check(unsafe { prigo_mj_step(&self.hooks, self.step2, m, d) })
    }

    /// `mj_jacSite(m, d, jacp, jacr, site)`.
    ///
    /// # Safety
    /// As [`MujocoLib::step1`]; `jacp` / `jacr` hold `3 nv` values, `site` < `nsite`.
    pub unsafe fn jac_site(&self, m: *const c_void, d: *const c_void, jacp: *mut f64, jacr: *mut f64, site: i32) -> Result<()> {
        check(unsafe { prigo_mj_jac_site(&self.hooks, self.jac_site, m, d, jacp, jacr, site) })
    }

    /// `mj_fullM(m, dst, qm)`.
    ///
    /// # Safety
    /// `m` a live model of this library, `dst` holds `nv * nv` values, `qm` `nM`.
    pub unsafe fn full_m(&self, m: *const c_void, dst: *mut f64, qm: *const f64) -> Result<()> {
        check(unsafe { prigo_mj_full_m(&self.hooks, self.full_m, m, dst, qm) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::CString;
    use std::path::PathBuf;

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

    /// The libmujoco of the project's virtualenv (`PRIGO_LIBMUJOCO` overrides), if any.
    fn libmujoco() -> Option<PathBuf> {
        if let Some(p) = std::env::var_os("PRIGO_LIBMUJOCO") {
            return Some(p.into());
        }
        let lib = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/lib");
        let site = std::fs::read_dir(lib).ok()?.filter_map(|e| e.ok()).find(|e| e.file_name().to_string_lossy().starts_with("python"))?;
        let dir = site.path().join("site-packages/mujoco");
        std::fs::read_dir(dir).ok()?.filter_map(|e| e.ok().map(|e| e.path())).find(|p| {
            p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("libmujoco.so."))
        })
    }

    type LoadXml = unsafe extern "C" fn(*const c_char, *const c_void, *mut c_char, c_int) -> *mut c_void;
    type MakeData = unsafe extern "C" fn(*const c_void) -> *mut c_void;
    type ResetKey = unsafe extern "C" fn(*const c_void, *mut c_void, c_int);
    type Delete = unsafe extern "C" fn(*mut c_void);

    /// Eight boxes at rest apart (compiling needs little memory) and a keyframe that stacks
    /// them into each other: stepping from it needs arena and stack for their contacts.
    fn pile_xml(memory: usize) -> String {
        let bodies: String = (0..8).map(|i| format!(r#"<body pos="{} 0 0.1"><freejoint/><geom type="box" size=".05 .05 .05"/></body>"#, 0.3 * i as f64)).collect();
        let key: Vec<String> = (0..8).map(|i| format!("0 0 {} 1 0 0 0", 0.04 + 0.001 * i as f64)).collect();
        format!(
            r#"<mujoco><size memory="{memory}"/><worldbody><geom type="plane" size="5 5 .1"/>{bodies}</worldbody><keyframe><key qpos="{}"/></keyframe></mujoco>"#,
            key.join(" ")
        )
    }

    unsafe extern "C" fn quiet(_: *const c_char) {}

    unsafe extern "C" fn outer_handler(_: *const c_char) {
        // Only installed to check that a guarded call restores it; MuJoCo never calls it.
        std::process::abort();
    }

    #[test]
    fn a_mujoco_error_in_a_step_is_a_typed_error_and_the_handler_is_restored() {
        let Some(path) = libmujoco() else {
            eprintln!("skipped: no libmujoco in .venv (set PRIGO_LIBMUJOCO)");
            return;
        };
        let raw = unsafe { Library::new(&path) }.unwrap();
        let version: VersionFn = *unsafe { raw.get(b"mj_version\0") }.unwrap();
        let lib = unsafe { MujocoLib::open(&path, version()) }.unwrap();
        let load: LoadXml = *unsafe { raw.get(b"mj_loadXML\0") }.unwrap();
        let make: MakeData = *unsafe { raw.get(b"mj_makeData\0") }.unwrap();
        let reset_key: ResetKey = *unsafe { raw.get(b"mj_resetDataKeyframe\0") }.unwrap();
        let reset: StepFn = *unsafe { raw.get(b"mj_resetData\0") }.unwrap();
        let (del_data, del_model): (Delete, Delete) = (*unsafe { raw.get(b"mj_deleteData\0") }.unwrap(), *unsafe { raw.get(b"mj_deleteModel\0") }.unwrap());
        // MuJoCo prints each warning (contacts dropped) to stdout, past the test harness.
        let set_warning: unsafe extern "C" fn(MsgFn) = *unsafe { raw.get(b"_mjPRIVATE__set_tls_warning_fn\0") }.unwrap();
        unsafe { set_warning(Some(quiet)) };
        let dir = std::env::temp_dir().join(format!("prigo-mjguard-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Where contacts (arena) and the solver's scratch (stack) collide depends on the
        // exact sizes, so scan: some sizes overflow the stack (an mju_error), the others
        // only drop contacts (a warning).
        let mut errors = Vec::new();
        for memory in (16 << 10..64 << 10).step_by(256) {
            let file = dir.join(format!("pile{memory}.xml"));
            std::fs::write(&file, pile_xml(memory)).unwrap();
            let cpath = CString::new(file.to_str().unwrap()).unwrap();
            let mut msg = [0 as c_char; 1000];
            let m = unsafe { load(cpath.as_ptr(), std::ptr::null(), msg.as_mut_ptr(), 1000) };
            if m.is_null() {
                continue; // too small to compile at all
            }
            let d = unsafe { make(m) };
            unsafe { reset_key(m, d, 0) };
            // A handler of the caller's (as the Python bindings install around their calls).
            unsafe { (lib.hooks.set_tls_error_fn)(Some(outer_handler)) };
            let step = unsafe { lib.step1(m, d).and_then(|()| lib.step2(m, d)) };
            if let Err(e) = step {
                errors.push(e.to_string());
                // The data is usable again after a reset.
                unsafe { reset(m, d) };
                unsafe { lib.step1(m, d).and_then(|()| lib.step2(m, d)) }.unwrap();
            }
            assert_eq!(unsafe { (lib.hooks.get_tls_error_fn)() }.map(|f| f as usize), Some(outer_handler as unsafe extern "C" fn(*const c_char) as usize));
            unsafe { (lib.hooks.set_tls_error_fn)(None) };
            unsafe { del_data(d) };
            unsafe { del_model(m) };
        }
        unsafe { set_warning(None) };
        std::fs::remove_dir_all(&dir).ok();
        eprintln!("{} of 192 memory sizes overflowed the stack", errors.len());
        assert!(!errors.is_empty(), "no memory size overflowed MuJoCo's stack");
        for e in &errors {
            assert!(e.starts_with("simulation: MuJoCo error: mj_stackAlloc: out of memory"), "{e}");
        }
    }
}
