//! prigo_harness._core: Python bindings of prigo-core. Type conversion and error
//! mapping only; the math lives in the core crate.

mod convert;
mod denoiser;
mod errors;
mod guidance;
mod layout;
mod lerobot;
mod models;
mod pose;
mod power;
mod records;
mod sampler;
mod soft;
mod stats;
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
    m.add_class::<lerobot::PyLeRobotPolicy>()?;
    m.add_class::<stepping::PyNativeStepper>()?;
    m.add_function(wrap_pyfunction!(models::demo_hash, m)?)?;
    m.add_function(wrap_pyfunction!(models::gemm_flops, m)?)?;
    m.add_function(wrap_pyfunction!(models::training_route, m)?)?;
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
    m.add_function(wrap_pyfunction!(tables::loss_rise_warnings, m)?)?;
    m.add_function(wrap_pyfunction!(stats::wilson_interval, m)?)?;
    m.add_function(wrap_pyfunction!(stats::mcnemar_exact, m)?)?;
    m.add_function(wrap_pyfunction!(stats::fisher_exact, m)?)?;
    m.add_function(wrap_pyfunction!(stats::welch_z_p, m)?)?;
    m.add_function(wrap_pyfunction!(stats::bootstrap_mean_ci, m)?)?;
    m.add_function(wrap_pyfunction!(power::parse_comparison, m)?)?;
    m.add_function(wrap_pyfunction!(power::default_primary, m)?)?;
    m.add_function(wrap_pyfunction!(power::paired_test, m)?)?;
    m.add_function(wrap_pyfunction!(power::holm, m)?)?;
    m.add_function(wrap_pyfunction!(power::mcnemar_power, m)?)?;
    m.add_function(wrap_pyfunction!(power::minimum_detectable_effect, m)?)?;
    m.add_function(wrap_pyfunction!(power::pairs_needed, m)?)?;
    m.add_function(wrap_pyfunction!(records::check_record, m)?)?;
    m.add_function(wrap_pyfunction!(records::parse_records, m)?)?;
    records::add_constants(m)?;
    Ok(())
}
