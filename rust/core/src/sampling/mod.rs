//! How a chunk is drawn: noise schedules, the DDPM / DDIM / flow-Euler steps, the
//! sampling loop that drives a [`sampler::Denoiser`], and PriGo's guided update.

pub mod ddim;
pub mod ddpm;
pub mod flow;
pub mod guidance;
pub mod sampler;
pub mod schedule;
pub mod step_rule;
