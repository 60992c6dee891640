//! Compiles the C shim that catches MuJoCo's fatal errors around the native step's
//! MuJoCo calls (`src/stepping/guard.c`, see its header for why it is C). It includes no
//! MuJoCo header, so the core still builds on a machine without MuJoCo.

fn main() {
    println!("cargo:rerun-if-changed=src/stepping/guard.c");
    cc::Build::new().file("src/stepping/guard.c").warnings(true).extra_warnings(true).compile("prigo_mjguard");
}
