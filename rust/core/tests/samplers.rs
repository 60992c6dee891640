//! Sampler properties: golden schedules, exactness on an oracle denoiser, eta = 0,
//! loss decrease under guidance, determinism, and typed errors from bad denoisers.

mod common;

use common::*;
use prigo_core::error::Error;
use prigo_core::labels::layout::ActionLayout;
use prigo_core::labels::primitive::Taxonomy;
use prigo_core::labels::scores::ScoreVariant;
use prigo_core::labels::soft::SoftConfig;
use prigo_core::rng::Rng;
use prigo_core::sampling::ddim::Ddim;
use prigo_core::sampling::ddpm::Ddpm;
use prigo_core::sampling::flow::{FlowConvention, FlowEuler};
use prigo_core::sampling::guidance::{EtaSchedule, Guidance, GuidanceConfig};
use prigo_core::sampling::sampler::{sample, Denoiser, DenoiserFailure, Scheduler};
use prigo_core::sampling::schedule::{BetaSchedule, DiffusionConfig, NoiseSchedule, PredictionType};
use prigo_core::shape::{ChunkShape, Normalizer};

const SHAPE: ChunkShape = ChunkShape { batch: 2, horizon: 16, dim: 7 };

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1e-300)
}

#[test]
fn schedules_match_diffusers_golden_values() {
    // Golden values from diffusers' formulas evaluated in float64 (numpy).
    let cases: [(BetaSchedule, usize, f64, f64, [(usize, f64, f64); 4]); 3] = [
        (
            BetaSchedule::SquaredcosCapV2,
            100,
            1e-4,
            0.02,
            [
                (0, 0.0006312815983416931, 0.9993687184016583),
                (1, 0.0011169370373218523, 0.9982524864661346),
                (50, 0.03154633936072582, 0.4782646329454781),
                (99, 0.999, 2.4285722793500615e-07),
            ],
        ),
        (
            BetaSchedule::Linear,
            1000,
            1e-4,
            0.02,
            [
                (0, 0.0001, 0.9999),
                (1, 0.00011991991991991993, 0.9997800920720721),
                (500, 0.010059959959959959, 0.07779665836502389),
                (999, 0.02, 4.035829765375676e-05),
            ],
        ),
        (
            BetaSchedule::ScaledLinear,
            1000,
            0.00085,
            0.012,
            [
                (0, 0.00085, 0.99915),
                (1, 0.0008546986554056862, 0.9982960278384514),
                (500, 0.00481495414171188, 0.2763326838229746),
                (999, 0.012, 0.004660098513077238),
            ],
        ),
    ];
    for (kind, t, b0, b1, golden) in cases {
        let s = NoiseSchedule::new(kind, t, b0, b1).unwrap();
        for (i, beta, acp) in golden {
            assert!(close(s.betas[i], beta, 1e-10), "{kind:?} beta[{i}] = {}", s.betas[i]);
            assert!(close(s.alphas_cumprod[i], acp, 1e-9), "{kind:?} acp[{i}] = {}", s.alphas_cumprod[i]);
        }
    }
}

fn no_clip(steps: usize) -> DiffusionConfig {
    DiffusionConfig {
        clip_sample: false,
        num_inference_steps: steps,
        ..Default::default()
    }
}

#[test]
fn single_steps_match_diffusers_golden_values() {
    // DDPM, N = 100, step from t = 50 with x = 0.5, eps = 0.1.
    let ddpm = Ddpm::new(no_clip(100)).unwrap();
    let i = ddpm.timesteps().iter().position(|&t| t == 50).unwrap();
    let mut rng = Rng::new(9);
    let n = rng.clone().normal();
    let out = ddpm.step(i, &[0.5], &[0.1], &mut rng);
    let (mean, var): (f64, f64) = (0.5036402536912808, 0.030604369329437383);
    assert!(close(out.pred_clean[0], 0.6185501549571804, 1e-9));
    assert!(close(out.prev_sample[0], mean + var.sqrt() * n, 1e-9));
    // DDIM, N = 10, step from t = 90 to 80.
    let ddim = Ddim::new(no_clip(10)).unwrap();
    assert_eq!(ddim.timesteps()[0], 90);
    let out = ddim.step(0, &[0.5], &[0.1], &mut Rng::new(0));
    assert!(close(out.pred_clean[0], 2.868230257210662, 1e-9));
    assert!(close(out.prev_sample[0], 0.9325924952714535, 1e-9));
}

/// The exact denoiser of a data set with one point `target`.
struct Oracle {
    target: Vec<f64>,
    alphas_cumprod: Vec<f64>,
    flow: Option<FlowConvention>,
}

impl Denoiser for Oracle {
    fn predict(&mut self, x: &[f64], _s: ChunkShape, t: f64, out: &mut [f64]) -> Result<(), DenoiserFailure> {
        for ((o, xi), a) in out.iter_mut().zip(x).zip(&self.target) {
            *o = match self.flow {
                None => {
                    let ab = self.alphas_cumprod[t as usize];
                    (xi - ab.sqrt() * a) / (1.0 - ab).sqrt()
                }
                Some(FlowConvention::NoiseAtZero) => (a - xi) / (1.0 - t),
                Some(FlowConvention::NoiseAtOne) => (xi - a) / t,
            };
        }
        Ok(())
    }
}

#[test]
fn samplers_are_exact_on_an_oracle_denoiser() {
    let mut rng = Rng::new(2);
    let target = random_chunk(&mut rng, SHAPE.len(), 0.5);
    let ddpm = Ddpm::new(no_clip(100)).unwrap();
    let acp = ddpm.alphas_cumprod().to_vec();
    let ddim = Ddim::new(no_clip(10)).unwrap();
    let cases: Vec<(Box<dyn Scheduler>, Option<FlowConvention>)> = vec![
        (Box::new(ddpm), None),
        (Box::new(ddim), None),
        (Box::new(FlowEuler::new(10, FlowConvention::NoiseAtZero).unwrap()), Some(FlowConvention::NoiseAtZero)),
        (Box::new(FlowEuler::new(10, FlowConvention::NoiseAtOne).unwrap()), Some(FlowConvention::NoiseAtOne)),
    ];
    for (sched, flow) in cases {
        let mut oracle = Oracle { target: target.clone(), alphas_cumprod: acp.clone(), flow };
        let out = sample(sched.as_ref(), &mut oracle, SHAPE, None, 4, None).unwrap();
        let err = out.sample.iter().zip(&target).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-6, "{flow:?}: max error {err}");
    }
}

fn schedulers() -> Vec<(&'static str, Box<dyn Scheduler>)> {
    vec![
        ("ddpm", Box::new(Ddpm::new(DiffusionConfig::default()).unwrap())),
        ("ddim", Box::new(Ddim::new(no_clip(10)).unwrap())),
        ("flow0", Box::new(FlowEuler::new(10, FlowConvention::NoiseAtZero).unwrap())),
        ("flow1", Box::new(FlowEuler::new(10, FlowConvention::NoiseAtOne).unwrap())),
    ]
}

fn guidance(rng: &mut Rng, eta: f64, scores: ScoreVariant, tax: Taxonomy) -> Guidance {
    let cfg = SoftConfig::new(ActionLayout::default(), tax, scores, 0.5).unwrap();
    let obj = random_objective(rng, cfg, SHAPE, true);
    let gcfg = GuidanceConfig { eta, ..Default::default() };
    Guidance::new(gcfg.check().unwrap(), obj, Normalizer::identity(7)).unwrap()
}

#[test]
fn eta_zero_is_bit_identical_to_unguided() {
    let mut rng = Rng::new(3);
    for (name, sched) in schedulers() {
        for scores in variants() {
            let g = guidance(&mut rng, 0.0, scores, Taxonomy::Full);
            let plain = sample(sched.as_ref(), &mut smooth_denoiser, SHAPE, None, 17, None).unwrap();
            let guided = sample(sched.as_ref(), &mut smooth_denoiser, SHAPE, None, 17, Some(&g)).unwrap();
            assert_eq!(plain.sample, guided.sample, "{name}");
            assert_eq!(guided.stats.len(), sched.n_steps(), "{name}: stats of every step");
        }
    }
}

#[test]
fn a_guided_step_lowers_the_loss() {
    let mut rng = Rng::new(4);
    let mut cases = 0;
    for (name, sched) in schedulers() {
        for scores in variants() {
            for tax in TAXONOMIES {
                for seed in 0..5 {
                    let g = guidance(&mut rng, 1e-3, scores, tax);
                    let out = sample(sched.as_ref(), &mut smooth_denoiser, SHAPE, None, seed, Some(&g)).unwrap();
                    for s in &out.stats {
                        for (b, a) in s.loss_before.iter().zip(&s.loss_after) {
                            assert!(a < b, "{name} {} {tax:?} step {}: {b} -> {a}", scores.name(), s.step);
                            cases += 1;
                        }
                    }
                }
            }
        }
    }
    assert!(cases > 1000);
}

#[test]
fn guidance_lowers_the_loss_of_the_final_sample() {
    let mut rng = Rng::new(6);
    for (name, sched) in schedulers() {
        let g = guidance(&mut rng, 0.05, ScoreVariant::Paper, Taxonomy::Full);
        let (mut plain_loss, mut guided_loss) = (0.0, 0.0);
        for seed in 0..10 {
            let p = sample(sched.as_ref(), &mut smooth_denoiser, SHAPE, None, seed, None).unwrap();
            let q = sample(sched.as_ref(), &mut smooth_denoiser, SHAPE, None, seed, Some(&g)).unwrap();
            plain_loss += g.loss_grad_normalized(&p.sample, None).iter().sum::<f64>();
            guided_loss += g.loss_grad_normalized(&q.sample, None).iter().sum::<f64>();
        }
        assert!(guided_loss < plain_loss, "{name}: {guided_loss} vs {plain_loss}");
    }
}

#[test]
fn same_seed_same_sample() {
    for (name, sched) in schedulers() {
        let a = sample(sched.as_ref(), &mut smooth_denoiser, SHAPE, None, 1, None).unwrap();
        let b = sample(sched.as_ref(), &mut smooth_denoiser, SHAPE, None, 1, None).unwrap();
        let c = sample(sched.as_ref(), &mut smooth_denoiser, SHAPE, None, 2, None).unwrap();
        assert_eq!(a, b, "{name}");
        assert_ne!(a.sample, c.sample, "{name}");
    }
}

#[test]
fn window_schedule_and_clipping() {
    let mut rng = Rng::new(8);
    let sched = FlowEuler::new(10, FlowConvention::NoiseAtZero).unwrap();
    let mut g = guidance(&mut rng, 0.5, ScoreVariant::Paper, Taxonomy::Full);
    g.config.window = (0.5, 1.0);
    g.config.eta_schedule = EtaSchedule::NoiseLevel;
    g.config.clip_grad_norm = Some(1e-3);
    g.config.repeats = 3;
    let out = sample(&sched, &mut smooth_denoiser, SHAPE, None, 0, Some(&g)).unwrap();
    let steps: Vec<usize> = out.stats.iter().map(|s| s.step).collect();
    assert_eq!(steps, vec![5, 6, 7, 8, 9]);
    for s in &out.stats {
        assert!((s.eta - 0.5 * (1.0 - s.step as f64 / 10.0)).abs() < 1e-12);
    }
    // Clipped: the guided sample moves by at most repeats * eta * clip per step.
    let plain = sample(&sched, &mut smooth_denoiser, SHAPE, None, 0, None).unwrap();
    let per = SHAPE.horizon * SHAPE.dim;
    let moved: f64 = plain.sample[..per].iter().zip(&out.sample[..per]).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
    assert!(moved > 0.0 && moved < 5.0 * 3.0 * 0.5 * 1e-3 * 1.01, "moved {moved}");
    assert!(GuidanceConfig { window: (0.6, 0.4), ..Default::default() }.validate().is_err());
    assert!(GuidanceConfig { eta: -1.0, ..Default::default() }.validate().is_err());
    assert!(GuidanceConfig { repeats: 0, ..Default::default() }.validate().is_err());
}

#[test]
fn bad_denoisers_give_typed_errors_naming_the_step() {
    let sched = Ddim::new(no_clip(10)).unwrap();
    let mut calls = 0;
    let mut nan_at_3 = |x: &[f64], _t: f64| {
        calls += 1;
        let mut v = x.to_vec();
        if calls == 4 {
            v[5] = f64::NAN;
        }
        v
    };
    match sample(&sched, &mut nan_at_3, SHAPE, None, 0, None) {
        Err(Error::NonFinite { what, index: 5, .. }) => assert!(what.contains("step 3"), "{what}"),
        other => panic!("{other:?}"),
    }
    let mut short = |x: &[f64], _t: f64| x[1..].to_vec();
    match sample(&sched, &mut short, SHAPE, None, 0, None) {
        Err(Error::Shape { what, .. }) => assert!(what.contains("step 0"), "{what}"),
        other => panic!("{other:?}"),
    }
    struct Failing;
    impl Denoiser for Failing {
        fn predict(&mut self, _: &[f64], _: ChunkShape, _: f64, _: &mut [f64]) -> Result<(), DenoiserFailure> {
            Err(DenoiserFailure::Failed("boom".into()))
        }
    }
    assert!(matches!(sample(&sched, &mut Failing, SHAPE, None, 0, None), Err(Error::Denoiser { step: 0, .. })));
    let bad_init = vec![f64::INFINITY; SHAPE.len()];
    assert!(matches!(
        sample(&sched, &mut smooth_denoiser, SHAPE, Some(bad_init), 0, None),
        Err(Error::NonFinite { .. })
    ));
    assert!(matches!(
        sample(&sched, &mut smooth_denoiser, SHAPE, Some(vec![0.0; 3]), 0, None),
        Err(Error::Shape { .. })
    ));
}

#[test]
fn option_names_round_trip_and_defaults_are_the_projects() {
    for b in [BetaSchedule::Linear, BetaSchedule::ScaledLinear, BetaSchedule::SquaredcosCapV2] {
        assert_eq!(BetaSchedule::parse(b.name()).unwrap(), b);
    }
    for p in [PredictionType::Epsilon, PredictionType::Sample] {
        assert_eq!(PredictionType::parse(p.name()).unwrap(), p);
    }
    for c in [FlowConvention::NoiseAtZero, FlowConvention::NoiseAtOne] {
        assert_eq!(FlowConvention::parse(c.name()).unwrap(), c);
    }
    for e in [EtaSchedule::Constant, EtaSchedule::NoiseLevel] {
        assert_eq!(EtaSchedule::parse(e.name()).unwrap(), e);
    }
    // suites/profiles.toml's [guidance] table.
    let g = GuidanceConfig::default();
    assert_eq!((g.eta, g.eta_schedule, g.window, g.repeats), (0.05, EtaSchedule::Constant, (0.0, 1.0), 1));
    let s = SoftConfig::default();
    assert_eq!((s.temperature, s.taxonomy, s.scores), (0.5, Taxonomy::Full, ScoreVariant::Paper));
    s.validate().unwrap();
    assert_eq!(Ddim::new(Ddim::default_config()).unwrap().timesteps().len(), Ddim::DEFAULT_STEPS);
    assert_eq!(FlowEuler::default().n_steps(), FlowEuler::DEFAULT_STEPS);
}
