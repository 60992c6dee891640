//! candle networks of the harness, trained and run on the CPU: the reference diffusion
//! and flow policies (a conditional 1-D U-Net, [`policy`]) and the PriGo primitive
//! classifier PANet ([`panet`]), with their training loops and checkpoint files.
//!
//! - [`params`]: seeded parameter creation, safetensors weights.
//! - [`layers`], [`text`], [`unet1d`]: building blocks, instruction vocabulary, U-Net.
//! - [`data`]: demonstrations, min-max normalisation, training windows.
//! - [`train`]: AdamW + EMA loop; [`train_policy`], [`train_panet`].
//! - [`checkpoint`]: the JSON + safetensors pair and its typed errors.
//! - [`denoiser`]: a policy network as a core `Denoiser`.
//! - [`fused`], [`fused_gemm`], [`fused_conv`], [`fused_attention`]: layers as single custom
//!   ops with hand-written gradients, and their GEMM; [`gemm_wide`]: the AVX-512 GEMM that
//!   training steps take.
//! - [`threads`]: inference on one thread, whatever `RAYON_NUM_THREADS` says.
//! - [`lerobot_unet`], [`lerobot_config`], [`lerobot_policy`]: LeRobot DiffusionPolicy
//!   checkpoints (`config.json` + `model.safetensors` + processors) run natively, with
//!   the inference ops of [`lerobot_ops`].

pub mod checkpoint;
pub mod data;
pub mod denoiser;
pub mod fused;
pub mod fused_attention;
pub mod fused_conv;
pub mod fused_gemm;
pub mod gemm_wide;
pub mod layers;
pub mod lerobot_config;
pub mod lerobot_ops;
pub mod lerobot_policy;
pub mod lerobot_unet;
pub mod panet;
pub mod params;
pub mod policy;
pub mod text;
pub mod threads;
pub mod train;
pub mod train_panet;
pub mod train_policy;
pub mod train_state;
pub mod unet1d;
