//! prigo_harness._core: Python bindings of prigo-core. Type conversion and error
//! mapping only; the math lives in the core crate.

mod convert;
mod denoiser;
mod errors;
mod guidance;
mod layout;
mod models;
mod pose;
mod sampler;
mod soft;
mod stepping;
mod tables;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<layout::PyActionLayout>()?;
    m.add_class::<guidance::PyGuidance>()?;
    m.add_class::<sampler::PySampler>()?;
    m.add_class::<models::PyNativePolicy>()?;
    m.add_class::<models::PyPanet>()?;
    m.add_class::<stepping::PyNativeStepper>()?;
    m.add_function(wrap_pyfunction!(models::demo_hash, m)?)?;
    m.add_function(wrap_pyfunction!(models::train_policy, m)?)?;
    m.add_function(wrap_pyfunction!(models::train_panet, m)?)?;
    m.add_function(wrap_pyfunction!(soft::hard_labels, m)?)?;
    m.add_function(wrap_pyfunction!(soft::soft_distribution, m)?)?;
    m.add_function(wrap_pyfunction!(soft::guidance_loss_grad, m)?)?;
    m.add_function(wrap_pyfunction!(soft::label_agreement, m)?)?;
    m.add_function(wrap_pyfunction!(soft::class_names, m)?)?;
    m.add_function(wrap_pyfunction!(pose::absolute_to_delta, m)?)?;
    m.add_function(wrap_pyfunction!(pose::delta_to_absolute, m)?)?;
    m.add_function(wrap_pyfunction!(tables::write_tables, m)?)?;
    m.add_function(wrap_pyfunction!(tables::wilson_interval, m)?)?;
    Ok(())
}
