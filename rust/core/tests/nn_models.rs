//! Tiny networks trained for a few steps: the loss falls, training is deterministic,
//! checkpoints round-trip, bad checkpoints are typed errors, native sampling works.

use prigo_core::labels::primitive::{Taxonomy, Thresholds};
use prigo_core::nn::data::Demos;
use prigo_core::nn::panet::{Panet, PanetConfig};
use prigo_core::nn::params::WeightDtype;
use prigo_core::nn::policy::{Policy, PolicyConfig, PolicyKind, SamplerKind};
use prigo_core::nn::train::{Keeping, OptimConfig};
use prigo_core::nn::train_panet::{train_panet, PanetTrainConfig};
use prigo_core::nn::train_policy::train_policy;
use prigo_core::nn::unet1d::UnetConfig;
use prigo_core::rng::Rng;
use prigo_core::Error;
use std::path::PathBuf;

const OBS: usize = 5;

/// Two "tasks": move forward then close the gripper, or move backward then open it;
/// the state is a noisy position and phase, so both nets have something to learn.
fn demos(episodes: usize, len: usize) -> Demos {
    let mut rng = Rng::new(7);
    let (mut obs, mut actions, mut ends, mut instr) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for e in 0..episodes {
        let forward = e % 2 == 0;
        let mut x = 0.0;
        for k in 0..len {
            let phase = k as f64 / len as f64;
            let dx = if phase < 0.6 { if forward { 0.5 } else { -0.5 } } else { 0.0 };
            let grip = if phase < 0.6 { -1.0 } else if forward { 1.0 } else { -1.0 };
            let rot = if (0.3..0.45).contains(&phase) { 0.3 } else { 0.0 };
            obs.extend([x, phase, if forward { 1.0 } else { -1.0 }, grip, 0.05 * rng.normal()]);
            actions.extend([dx, 0.0, 0.0, rot, 0.0, 0.0, grip]);
            x += 0.05 * dx;
        }
        ends.push((e + 1) * len);
        instr.push(if forward { "push the block forward and grasp it" } else { "pull the block back" }.to_string());
    }
    Demos::new(obs, OBS, actions, 7, ends, instr).unwrap()
}

fn tiny_policy(kind: PolicyKind) -> PolicyConfig {
    let mut cfg = PolicyConfig::new(kind, OBS, 7);
    cfg.horizon = 8;
    cfg.n_action_steps = 4;
    cfg.text_dim = 8;
    cfg.unet = UnetConfig {
        down_dims: vec![16, 32],
        time_embed_dim: 16,
        n_groups: 4,
        ..cfg.unet
    };
    cfg
}

fn tiny_panet() -> PanetConfig {
    let mut cfg = PanetConfig::new(OBS, Taxonomy::Full, Thresholds::new(0.1, 0.1, 0.1).unwrap());
    cfg.width = 16;
    cfg.heads = 2;
    cfg.queries = 4;
    cfg.qformer_layers = 1;
    cfg.head_hidden = 32;
    cfg
}

fn opt(steps: usize) -> OptimConfig {
    OptimConfig {
        steps,
        batch_size: 32,
        lr: 3e-3,
        warmup_steps: 5,
        log_every: 10,
        seed: 3,
        ..Default::default()
    }
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("prigo-nn-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("model")
}

fn quiet() -> impl FnMut(usize, f64) -> prigo_core::Result<()> {
    |_, _| Ok(())
}

#[test]
fn policies_learn_deterministically_and_round_trip() {
    let d = demos(6, 24);
    for kind in [PolicyKind::Diffusion, PolicyKind::Flow] {
        let a = train_policy(&d, tiny_policy(kind), &opt(60), WeightDtype::F32, &mut quiet(), &Keeping::default(), serde_json::Value::Null).unwrap();
        let losses = &a.meta.training.losses;
        assert!(losses.last().unwrap().loss < 0.9 * losses[0].loss, "{kind:?} loss did not fall: {losses:?}");
        let b = train_policy(&d, tiny_policy(kind), &opt(60), WeightDtype::F32, &mut quiet(), &Keeping::default(), serde_json::Value::Null).unwrap();
        for (k, t) in &a.weights {
            let diff = (t - &b.weights[k]).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            assert_eq!(diff, 0.0, "{kind:?} {k} differs between two runs with one seed");
        }
        let sampler = match kind {
            PolicyKind::Diffusion => SamplerKind::Ddim(5),
            PolicyKind::Flow => SamplerKind::Euler(5),
        };
        let obs: Vec<f64> = d.obs[..2 * OBS].to_vec();
        let out = a.sample_chunk(&obs, &["push the block forward, unseen words"], sampler, None, 1, None).unwrap();
        assert_eq!(out.sample.len(), 8 * 7);
        assert!(out.sample.iter().all(|v| v.is_finite()));
        // f32 round trip: bit-identical samples.
        let path = tmp(&format!("{kind:?}"));
        a.save(&path).unwrap();
        let back = Policy::load(&path.with_extension("json")).unwrap();
        let again = back.sample_chunk(&obs, &["push the block forward, unseen words"], sampler, None, 1, None).unwrap();
        assert_eq!(out.sample, again.sample);
        assert_eq!(back.meta.data_hash, d.hash());
        // A DDPM chunk from a flow policy (or Euler from DP) is a config error.
        let wrong = match kind {
            PolicyKind::Diffusion => SamplerKind::Euler(5),
            PolicyKind::Flow => SamplerKind::Ddpm(5),
        };
        assert!(matches!(a.sample_chunk(&obs, &["x"], wrong, None, 1, None), Err(Error::Config(_))));
    }
}

#[test]
fn the_wide_training_gemm_trains_as_gemms_kernels_do() {
    // OptimConfig::wide_gemms routes the step's GEMMs to nn/gemm_wide.rs (AVX-512) or keeps
    // gemm's kernels: the same sums in another order, so the loss curves agree to rounding.
    let d = demos(6, 24);
    for kind in [PolicyKind::Diffusion, PolicyKind::Flow] {
        let run = |wide: bool| train_policy(&d, tiny_policy(kind), &OptimConfig { wide_gemms: wide, ..opt(40) }, WeightDtype::F32, &mut quiet(), &Keeping::default(), serde_json::Value::Null).unwrap();
        let (a, b) = (run(true), run(false));
        let (la, lb) = (&a.meta.training.losses, &b.meta.training.losses);
        assert_eq!(la.len(), lb.len());
        for (x, y) in la.iter().zip(lb) {
            assert!((x.loss - y.loss).abs() <= 1e-3 * y.loss.abs(), "{kind:?} step {}: {} vs {}", x.step, x.loss, y.loss);
        }
        assert!(max_diff(&a, &b) < 1e-3, "{kind:?} weights differ by {}", max_diff(&a, &b));
        // Each checkpoint records its route; one trained before the field existed reads as gemm's.
        assert_eq!(a.meta.training.gemm, prigo_core::nn::gemm_wide::training_route(true));
        assert_eq!(b.meta.training.gemm, "gemm");
    }
    let shipped = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../checkpoints/libero_goal/fp.json");
    assert_eq!(Policy::load(&shipped).unwrap().meta.training.gemm, "gemm");
}

fn max_diff(a: &Policy, b: &Policy) -> f32 {
    a.weights.iter().map(|(k, t)| (t - &b.weights[k]).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap()).fold(0.0, f32::max)
}

#[test]
fn a_stopped_training_resumes_to_the_uninterrupted_weights() {
    let d = demos(6, 24);
    let dir = tmp("resume").parent().unwrap().to_path_buf();
    let keep = Keeping { state: Some(dir.join("state.safetensors")), state_every: 20, snapshot_every: 20, snapshot_dir: Some(dir.join("snapshots")) };
    for kind in [PolicyKind::Diffusion, PolicyKind::Flow] {
        let whole = train_policy(&d, tiny_policy(kind), &opt(60), WeightDtype::F32, &mut quiet(), &Keeping::default(), serde_json::Value::Null).unwrap();
        // Stopped by the progress callback at step 30 (as Ctrl-C stops it): the state is saved there.
        let mut stop = |step: usize, _: f64| if step >= 30 { Err(Error::config("stopped")) } else { Ok(()) };
        let info = serde_json::json!({"init_states": {"t": [1000]}});
        assert!(train_policy(&d, tiny_policy(kind), &opt(60), WeightDtype::F32, &mut stop, &keep, info.clone()).is_err());
        assert!(keep.state.as_ref().unwrap().exists());
        // A state is another run's when anything that decides the result differs.
        let e = train_policy(&d, tiny_policy(kind), &OptimConfig { lr: 1e-3, ..opt(60) }, WeightDtype::F32, &mut quiet(), &keep, info.clone()).err().expect("another run's state was resumed");
        assert!(e.to_string().contains("another training run"), "{e}");
        let resumed = train_policy(&d, tiny_policy(kind), &opt(60), WeightDtype::F32, &mut quiet(), &keep, info.clone()).unwrap();
        assert_eq!(max_diff(&whole, &resumed), 0.0, "{kind:?}: a resumed run differs from an uninterrupted one");
        assert_eq!(whole.meta.training.losses, resumed.meta.training.losses);
        assert!(!keep.state.as_ref().unwrap().exists(), "a finished run leaves no state behind");
        // Snapshots of the EMA weights at steps 20 and 40, with the provenance.
        let snap = Policy::load(&keep.snapshot_path(40).unwrap()).unwrap();
        assert_eq!((snap.meta.training.steps, &snap.meta.info), (40, &info));
        assert!(max_diff(&snap, &whole) > 0.0);
        assert!(keep.snapshot_path(20).unwrap().with_extension("json").exists());
        assert!(!keep.snapshot_path(60).unwrap().with_extension("json").exists(), "the last step is the checkpoint itself");
        // Times count every session: the step-40 snapshot (after the restart) took longer
        // than the step-20 one (before the stop), and the checkpoint longer still.
        let early = Policy::load(&keep.snapshot_path(20).unwrap()).unwrap().meta.training.seconds;
        let late = snap.meta.training.seconds;
        assert!(0.0 < early && early < late && late < resumed.meta.training.seconds, "{kind:?}: {early} {late} {}", resumed.meta.training.seconds);
    }
}

#[test]
fn f16_checkpoint_is_close() {
    let d = demos(4, 16);
    let p = train_policy(&d, tiny_policy(PolicyKind::Flow), &opt(5), WeightDtype::F16, &mut quiet(), &Keeping::default(), serde_json::Value::Null).unwrap();
    let path = tmp("f16");
    p.save(&path).unwrap();
    let back = Policy::load(&path).unwrap();
    let obs: Vec<f64> = d.obs[..2 * OBS].to_vec();
    let a = p.sample_chunk(&obs, &["pull"], SamplerKind::Euler(4), None, 0, None).unwrap();
    let b = back.sample_chunk(&obs, &["pull"], SamplerKind::Euler(4), None, 0, None).unwrap();
    let err = a.sample.iter().zip(&b.sample).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(err < 0.05, "f16 weights moved the sample by {err}");
}

#[test]
fn bad_checkpoints_are_typed_errors() {
    let d = demos(4, 16);
    let p = train_policy(&d, tiny_policy(PolicyKind::Diffusion), &opt(2), WeightDtype::F32, &mut quiet(), &Keeping::default(), serde_json::Value::Null).unwrap();
    let path = tmp("bad");
    let is_ckpt = |r: prigo_core::Result<Policy>| matches!(r, Err(Error::Checkpoint(_)));
    assert!(is_ckpt(Policy::load(&path.with_file_name("missing"))));
    p.save(&path).unwrap();
    let st = path.with_extension("safetensors");
    let json = path.with_extension("json");
    let bytes = std::fs::read(&st).unwrap();
    std::fs::write(&st, &bytes[..bytes.len() / 2]).unwrap();
    assert!(is_ckpt(Policy::load(&path)), "truncated weights");
    std::fs::write(&st, &bytes).unwrap();
    let text = std::fs::read_to_string(&json).unwrap();
    std::fs::write(&json, &text[..text.len() / 2]).unwrap();
    assert!(is_ckpt(Policy::load(&path)), "truncated JSON");
    // Another architecture than the weights: wider U-Net in the JSON.
    std::fs::write(&json, text.replace("\"down_dims\": [\n        16,", "\"down_dims\": [\n        24,")).unwrap();
    assert!(is_ckpt(Policy::load(&path)), "mismatched dims");
    std::fs::write(&json, text.replace("prigo-policy", "prigo-panet")).unwrap();
    assert!(is_ckpt(Policy::load(&path)), "wrong format");
    std::fs::write(&json, &text).unwrap();
    assert!(Policy::load(&path).is_ok());
    assert!(matches!(Panet::load(&path), Err(Error::Checkpoint(_))));
}

#[test]
fn panet_learns_and_round_trips() {
    let d = demos(10, 24);
    let (a, eval) = train_panet(&d, tiny_panet(), &PanetTrainConfig::default(), &opt(80), WeightDtype::F32, &mut quiet(), &Keeping::default()).unwrap();
    let losses = &a.meta.training.losses;
    assert!(losses.last().unwrap().loss < 0.7 * losses[0].loss, "PANet loss did not fall: {losses:?}");
    assert_eq!(eval.confusion.len(), 8);
    assert_eq!(eval.confusion.iter().flatten().sum::<usize>(), eval.n);
    assert_eq!(eval.n, 2 * 24, "episodes 4 and 9 are held out");
    let obs: Vec<f64> = d.obs[..2 * OBS].to_vec();
    let p = a.predict(&obs, &["totally new words"]).unwrap();
    assert_eq!(p.len(), 8);
    assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-5);
    let path = tmp("panet");
    a.save(&path).unwrap();
    let back = Panet::load(&path).unwrap();
    assert_eq!(back.predict(&obs, &["totally new words"]).unwrap(), p);
    assert!(back.meta.training.eval.get("accuracy").is_some());
    assert!(matches!(a.predict(&obs[..3], &["x"]), Err(Error::Shape { .. })));
}

/// The demos' moves and gripper in Meta-World's 4-D layout (dx, dy, dz, effort).
fn demos_4d(episodes: usize, len: usize) -> Demos {
    let d = demos(episodes, len);
    let actions: Vec<f64> = d.actions.chunks(7).flat_map(|a| [a[1], a[0], a[2], a[6]]).collect();
    Demos::new(d.obs.clone(), OBS, actions, 4, (1..=episodes).map(|e| e * len).collect(), d.instructions.clone()).unwrap()
}

#[test]
fn panet_without_rotation_never_predicts_a_rotation_class() {
    use prigo_core::labels::layout::ActionLayout;
    let d = demos_4d(6, 24);
    for tax in [Taxonomy::Full, Taxonomy::NoPushPull, Taxonomy::NoHybrid] {
        let mut cfg = tiny_panet();
        cfg.taxonomy = tax;
        cfg.layout = ActionLayout::metaworld();
        let (a, eval) = train_panet(&d, cfg, &PanetTrainConfig::default(), &opt(20), WeightDtype::F32, &mut quiet(), &Keeping::default()).unwrap();
        assert_eq!(eval.confusion.len(), tax.n_classes());
        let p = a.predict(&d.obs[..2 * OBS], &["pull the block back"]).unwrap();
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-5);
        let layout = ActionLayout::metaworld();
        for (k, v) in p.iter().enumerate() {
            assert_eq!(*v == 0.0, !tax.class_possible(&layout, k), "{tax:?} class {k}: {v}");
        }
        // The layout survives the checkpoint.
        let path = tmp(&format!("panet4d-{}", tax.name()));
        a.save(&path).unwrap();
        assert_eq!(Panet::load(&path).unwrap().config().layout, layout);
    }
}

/// For every shipped policy of `suites` and each (name, sampler) of `samplers` and batch of
/// `batches`: the chunk sampled with `reference` kernels and with the default ones, from the
/// same seeded observations and noise, handed to `check(label, reference, default)`;
/// returns how many policies were found.
fn compare_shipped_chunks(
    suites: &[&str],
    samplers: [(&str, SamplerKind); 2],
    batches: [usize; 2],
    seed: u64,
    reference: prigo_core::nn::fused::Kernels,
    mut check: impl FnMut(&str, &[f64], &[f64]),
) -> usize {
    use prigo_core::nn::fused::with_kernels;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../checkpoints");
    let mut seen = 0;
    for suite in suites {
        for (name, sampler) in samplers {
            let path = root.join(suite).join(format!("{name}.json"));
            if !path.is_file() {
                continue;
            }
            let p = Policy::load(&path).unwrap();
            let cfg = p.config().clone();
            let task = p.meta.vocab.words.join(" ");
            for batch in batches {
                let mut rng = Rng::new(seed);
                let obs: Vec<f64> = (0..batch * cfg.n_obs_steps * cfg.obs_dim).map(|_| 0.3 * rng.normal()).collect();
                let texts = vec![task.as_str(); batch];
                let theirs = {
                    let _g = with_kernels(reference);
                    p.sample_chunk(&obs, &texts, sampler, None, 5, None).unwrap().sample
                };
                let ours = p.sample_chunk(&obs, &texts, sampler, None, 5, None).unwrap().sample;
                check(&format!("{suite}/{name} {sampler:?} B={batch}"), &theirs, &ours);
            }
            seen += 1;
        }
    }
    assert!(seen > 0, "shipped checkpoints not found under {}", root.display());
    seen
}

/// The shipped reference policies sample the same chunks on the fused kernels (the
/// default) as on the op graph they replaced, within 2e-5 (DDIM-10 / Euler-10, B = 1
/// and B = 3, guided chunks aside: guidance only adds the same gradient steps). Every
/// checkpoint the fused kernels were written against stayed within 1e-5; the libero_long
/// DP rebuilt on 2026-12-24 differs by 1.6e-5 at B = 1 (float32 sums in two orders through
/// ten DDIM steps), every other shipped policy by at most 6.2e-6.
#[test]
fn shipped_policies_sample_the_same_chunks_on_fused_kernels() {
    let mut largest = 0.0f64;
    let samplers = [("dp", SamplerKind::Ddim(10)), ("fp", SamplerKind::Euler(10))];
    let seen = compare_shipped_chunks(&["libero_goal", "libero_long", "chains", "metaworld_mt10"], samplers, [1, 3], 7,
                                      prigo_core::nn::fused::Kernels::Graph, |label, graph, fused| {
        let worst = graph.iter().zip(fused).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(worst <= 2e-5, "{label}: fused and graph chunks differ by {worst}");
        largest = largest.max(worst);
    });
    assert!(seen >= 4, "{seen} shipped policies found");
    // The two kernels sum in other orders: identical chunks everywhere would mean the
    // graph guard never reached the sampling thread (see nn::threads).
    assert!(largest > 0.0, "fused and graph chunks are bit-identical: the kernel choice did not take effect");
}

/// The frozen k-major convs (`nn::fused_conv::FrozenConv`, what a loaded policy samples
/// with at small batches) change no bit of any shipped policy's chunk: the same samples as
/// with every conv on its trainable op (`Kernels::FusedTrainable`, how the committed records
/// were sampled), at B = 1 (FrozenConv's layers) and B = 8 (the trainable op's), Euler and
/// DDPM-10 with its noise.
#[test]
fn shipped_policies_sample_bit_identical_chunks_on_frozen_convs() {
    let suites = ["libero_spatial", "libero_object", "libero_goal", "libero_long", "chains", "metaworld_mt10"];
    let samplers = [("dp", SamplerKind::Ddpm(10)), ("fp", SamplerKind::Euler(10))];
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let seen = compare_shipped_chunks(&suites, samplers, [1, 8], 11, prigo_core::nn::fused::Kernels::FusedTrainable,
                                      |label, trainable, frozen| assert_eq!(bits(trainable), bits(frozen), "{label}"));
    assert!(seen >= 12, "{seen} shipped policies found");
}

/// Every shipped PANet predicts the same distributions on the forward-only fused
/// LayerNorm and attention ops (the default for a loaded PANet) as on the op graph its
/// training uses, within 1e-5 (B = 1 and B = 3, instructions of different lengths so the
/// padding bias is exercised), and bit-identically again from the text cache.
#[test]
fn shipped_panets_predict_the_same_on_fused_kernels() {
    use prigo_core::nn::fused::{with_kernels, Kernels};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../checkpoints");
    let (mut seen, mut largest) = (0, 0.0f64);
    for suite in ["libero_spatial", "libero_object", "libero_goal", "libero_long", "chains", "metaworld_mt10"] {
        for tax in ["full", "no_push_pull", "no_hybrid"] {
            let path = root.join(suite).join(format!("panet_{tax}.json"));
            if !path.is_file() {
                continue;
            }
            let p = Panet::load(&path).unwrap();
            let cfg = p.config().clone();
            let words = &p.meta.vocab.words;
            let long = words.join(" ");
            let short = words.iter().take(3).cloned().collect::<Vec<_>>().join(" ");
            for texts in [vec![long.as_str()], vec![short.as_str(), long.as_str(), "words it never saw"]] {
                let mut rng = Rng::new(11);
                let obs: Vec<f64> = (0..texts.len() * cfg.n_obs_steps * cfg.obs_dim).map(|_| 0.3 * rng.normal()).collect();
                let graph = {
                    let _g = with_kernels(Kernels::Graph);
                    p.predict(&obs, &texts).unwrap()
                };
                let fused = p.predict(&obs, &texts).unwrap();
                // The second call takes the instruction's encoding from the text cache.
                assert_eq!(p.predict(&obs, &texts).unwrap(), fused, "{suite}/{tax}: a cached text encoding changed the prediction");
                let worst = graph.iter().zip(&fused).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                assert!(worst <= 1e-5, "{suite}/{tax} B={}: fused and graph predictions differ by {worst}", texts.len());
                largest = largest.max(worst);
            }
            seen += 1;
        }
    }
    assert!(seen >= 12, "shipped PANets not found under {}", root.display());
    assert!(largest > 0.0, "fused and graph predictions are bit-identical: the kernel choice did not take effect");
}
