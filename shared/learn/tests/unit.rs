//! Unit tests of the algorithm pieces: distribution, HER, Polyak, config, save/load, determinism.
//! Run: cargo test --release -p gdgr-learn --test unit

use burn::tensor::{Device, Tensor, TensorData};
use gdgr_core::{EnvConfig, Maze};
use gdgr_learn::dist::{
    log_one_minus_tanh_sq, log_prob_from_noise, log_prob_of_action, noise_constant, sample_tensor,
};
use gdgr_learn::her::{Batch, EnvTransition, HerBuffer};
use gdgr_learn::nets::{Critic, InputScaling};
use gdgr_learn::sac::polyak_update;
use gdgr_learn::{LearnerConfig, Policy, Trainer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn gauss_pdf(u: f64, m: f64, s: f64) -> f64 {
    let z = (u - m) / s;
    (-0.5 * z * z).exp() / (s * (2.0 * std::f64::consts::PI).sqrt())
}

/// P(a1 < tanh(U) < a2) for U ~ N(m, s^2), by Simpson's rule in u.
fn squashed_prob(a1: f64, a2: f64, m: f64, s: f64) -> f64 {
    let (u1, u2) = (a1.atanh(), a2.atanh());
    let n = 2000;
    let h = (u2 - u1) / n as f64;
    let mut acc = gauss_pdf(u1, m, s) + gauss_pdf(u2, m, s);
    for i in 1..n {
        acc += gauss_pdf(u1 + i as f64 * h, m, s) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    acc * h / 3.0
}

#[test]
fn tanh_gaussian_log_prob_matches_numeric_density() {
    let cases = [
        ([0.3f32, -0.7f32], [-0.5f32, 0.2f32], [0.2f32, -0.4f32]),
        ([1.5, 0.0], [-1.0, -2.0], [0.9, 0.05]),
        ([-2.0, 0.8], [0.5, -0.3], [-0.97, 0.6]),
    ];
    for (mean, log_std, a) in cases {
        let ours = log_prob_of_action(mean, log_std, a) as f64;
        // numeric: product over dims of P(box) / width, box half width 1e-4
        let mut numeric = 0.0;
        for j in 0..2 {
            let w = 1e-4;
            let p = squashed_prob(
                a[j] as f64 - w,
                a[j] as f64 + w,
                mean[j] as f64,
                (log_std[j] as f64).exp(),
            );
            numeric += (p / (2.0 * w)).ln();
        }
        assert!(
            (ours - numeric).abs() < 2e-3,
            "mean {mean:?} log_std {log_std:?} a {a:?}: {ours} vs {numeric}"
        );
    }
}

#[test]
fn log_prob_from_noise_agrees_with_log_prob_of_action_and_is_stable() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..200 {
        let mean: [f32; 2] = [rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)];
        let log_std: [f32; 2] = [rng.random_range(-2.0..0.5), rng.random_range(-2.0..0.5)];
        let eps: [f32; 2] = [rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)];
        let u = [
            mean[0] + log_std[0].exp() * eps[0],
            mean[1] + log_std[1].exp() * eps[1],
        ];
        let a = [u[0].tanh(), u[1].tanh()];
        if a.iter().any(|x: &f32| x.abs() > 0.999) {
            continue;
        }
        let l1 = log_prob_from_noise(mean, log_std, eps);
        let l2 = log_prob_of_action(mean, log_std, a);
        assert!((l1 - l2).abs() < 2e-2 * (1.0 + l1.abs()), "{l1} vs {l2}");
    }
    // the tanh correction never overflows
    for u in [-100.0f32, -20.0, -1e-3, 0.0, 5.0, 40.0, 1e4] {
        let v = log_one_minus_tanh_sq(u);
        assert!(v.is_finite(), "u {u}: {v}");
        let direct = ((1.0 - (u as f64).tanh().powi(2)).ln()) as f32;
        if direct.is_finite() && u.abs() < 8.0 {
            assert!((v - direct).abs() < 1e-4, "u {u}: {v} vs {direct}");
        }
    }
    let big = log_prob_from_noise([30.0, -30.0], [2.0, 2.0], [3.0, -3.0]);
    assert!(big.is_finite());
}

#[test]
fn tensor_sampler_matches_host_formula() {
    let device = Device::flex();
    let mean = [0.4f32, -1.2, 2.5, 0.0];
    let log_std = [-0.3f32, 0.1, -1.5, 1.0];
    let eps = [0.5f32, -1.0, 2.0, 0.3];
    let t = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [2, 2]), &device);
    let c: Vec<f32> = eps.chunks(2).map(noise_constant).collect();
    let (a, lp) = sample_tensor(
        t(&mean),
        t(&log_std),
        t(&eps),
        Tensor::from_data(TensorData::new(c, [2, 1]), &device),
    );
    let a = a.into_data().try_to_vec::<f32>().unwrap();
    let lp = lp.into_data().try_to_vec::<f32>().unwrap();
    for i in 0..2 {
        let m = [mean[2 * i], mean[2 * i + 1]];
        let s = [log_std[2 * i], log_std[2 * i + 1]];
        let e = [eps[2 * i], eps[2 * i + 1]];
        let host = log_prob_from_noise(m, s, e);
        assert!((lp[i] - host).abs() < 1e-4, "{} vs {host}", lp[i]);
        for j in 0..2 {
            assert!((a[2 * i + j] - (m[j] + s[j].exp() * e[j]).tanh()).abs() < 1e-6);
        }
    }
}

fn fill_buffer(buf: &mut HerBuffer, rng: &mut ChaCha8Rng, episodes: usize) -> Vec<(u64, u64)> {
    // episodes of random lengths on a straight line; returns (start, end) absolute ranges
    let mut ranges = Vec::new();
    for _ in 0..episodes {
        let len = rng.random_range(1..40);
        let start = buf.written();
        let goal = [rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0)];
        let mut p = [rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0)];
        for _ in 0..len {
            let next = [
                p[0] + rng.random_range(-0.1..0.1),
                p[1] + rng.random_range(-0.1..0.1),
            ];
            buf.push(
                0,
                EnvTransition {
                    obs: [p[0], p[1], 0.0, 0.0],
                    action: [0.1, -0.1],
                    next_obs: [next[0], next[1], 0.0, 0.0],
                    desired_goal: goal,
                },
            );
            p = next;
        }
        buf.end_episode(0);
        ranges.push((start, start + len as u64));
    }
    ranges
}

#[test]
fn her_future_goals_come_from_later_in_the_same_episode_and_rewards_are_recomputed() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let env = EnvConfig::default();
    let scaling = InputScaling {
        position_scale: 5.5,
        velocity_scale: 5.0,
        relative_goal: false,
    };
    for capacity in [100_000usize, 500] {
        // 500: the ring buffer wraps many times
        let mut buf = HerBuffer::new(capacity, 1);
        let ranges = fill_buffer(&mut buf, &mut rng, 300);
        let mut batch = Batch::new(4096, scaling.input_dim());
        buf.sample(&mut rng, 0.8, 1, 0.99, &env, &[scaling.into()], &mut batch);
        let mut relabelled = 0;
        let mut successes = 0;
        for i in 0..batch.size {
            let idx = batch.index[i];
            assert!(idx >= buf.written() - buf.len() as u64 && idx < buf.written());
            let (s, e) = *ranges.iter().find(|(s, e)| *s <= idx && idx < *e).unwrap();
            let t = buf.get(idx);
            if batch.relabelled[i] {
                relabelled += 1;
                let gi = batch.goal_index[i];
                assert!(
                    gi >= idx && gi < e && gi >= s,
                    "future index {gi} not in [{idx}, {e})"
                );
                let g = buf.get(gi).next_obs;
                assert_eq!(batch.goal[i], [g[0], g[1]]);
            } else {
                assert_eq!(batch.goal[i], t.desired_goal);
                assert_eq!(batch.goal_index[i], idx);
            }
            let g = batch.goal[i];
            let d = ((t.next_obs[0] - g[0]).powi(2) + (t.next_obs[1] - g[1]).powi(2)).sqrt();
            assert_eq!(batch.reward[i], env.reward(d));
            assert_eq!(
                batch.not_done[i],
                if env.reward(d) == 0.0 { 0.0 } else { 1.0 }
            );
            assert_eq!(batch.discount[i], 0.99 * batch.not_done[i]);
            if batch.reward[i] == 0.0 {
                successes += 1;
            }
            // features: scaled obs then goal
            let row = &batch.input[i * 6..(i + 1) * 6];
            assert!((row[0] - t.obs[0] / 5.5).abs() < 1e-6 && (row[4] - g[0] / 5.5).abs() < 1e-6);
            let row = &batch.input_action[i * 8..(i + 1) * 8];
            assert_eq!(&row[6..8], &t.action);
        }
        let frac = relabelled as f64 / batch.size as f64;
        assert!((frac - 0.8).abs() < 0.03, "relabel fraction {frac}");
        assert!(
            successes > 0,
            "future goals within 0.45 m must give zero rewards"
        );
    }
}

#[test]
fn polyak_update_is_tau_weighted_average() {
    let device = Device::flex();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let online = Critic::new(6, &[8, 8], &mut rng, &device);
    let target = Critic::new(6, &[8, 8], &mut rng, &device);
    let flat = |c: &Critic| -> Vec<f32> {
        let mut v = Vec::new();
        for l in c.hidden.iter().chain(std::iter::once(&c.head)) {
            v.extend(l.weight.val().into_data().try_to_vec::<f32>().unwrap());
            v.extend(l.bias.val().into_data().try_to_vec::<f32>().unwrap());
        }
        v
    };
    let (o, t) = (flat(&online), flat(&target));
    let updated = polyak_update(target, &online, 0.1);
    let u = flat(&updated);
    assert_eq!(u.len(), o.len());
    for i in 0..u.len() {
        let want = 0.1 * o[i] + 0.9 * t[i];
        assert!((u[i] - want).abs() < 1e-6, "{} vs {want}", u[i]);
    }
    // tau = 1 copies
    let copy = polyak_update(updated, &online, 1.0);
    assert_eq!(flat(&copy), o);
}

#[test]
fn paper_preset_has_exactly_the_papers_values() {
    let p = LearnerConfig::paper();
    assert_eq!(p.buffer_size, 1_000_000);
    assert_eq!(p.learning_starts, 1_500);
    assert_eq!(p.learning_rate, 3e-4);
    assert_eq!(p.batch_size, 256);
    assert_eq!(p.tau, 0.005);
    assert_eq!(p.gamma, 0.99);
    assert_eq!(p.train_freq, 1);
    assert_eq!(p.gradient_steps, 1);
    assert_eq!(p.actor_hidden, vec![256, 256]);
    assert_eq!(p.critic_hidden, vec![256, 256]);
    assert_eq!(p.her_k, 4);
    assert_eq!(p.her_strategy, gdgr_learn::HerStrategy::Future);
    assert_eq!(p.relabel_probability(), 0.8);
    assert_eq!(p.target_entropy, -2.0);
    assert_eq!(p.num_envs, 1);
    assert_eq!(p.train_episode_steps, 1000);
}

#[test]
fn config_file_tables_equal_the_presets_and_unknown_fields_are_refused() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/learner.toml");
    assert_eq!(
        LearnerConfig::load(path, "paper").unwrap(),
        LearnerConfig::paper()
    );
    assert_eq!(
        LearnerConfig::load(path, "fast").unwrap(),
        LearnerConfig::fast()
    );
    assert_eq!(
        LearnerConfig::load(path, "transfer").unwrap(),
        LearnerConfig::transfer()
    );
    // a configuration saved before the local input existed reads as global
    let mut old = serde_json::to_value(LearnerConfig::fast()).unwrap();
    for k in ["input", "local_patch_radius", "local_waypoints"] {
        old.as_object_mut().unwrap().remove(k);
    }
    let old: LearnerConfig = serde_json::from_value(old).unwrap();
    assert_eq!(old, LearnerConfig::fast());
    let e = LearnerConfig::fast()
        .with_overrides(&["local_patch_radius=9"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("local_patch_radius"), "{e}");
    let text = std::fs::read_to_string(path).unwrap();
    let bad = text.replacen("[paper]\n", "[paper]\nbogus_field = 1\n", 1);
    let e = LearnerConfig::from_toml_str(&bad, "paper")
        .unwrap_err()
        .to_string();
    assert!(e.contains("bogus_field"), "{e}");
    assert!(
        LearnerConfig::from_toml_str(&text, "nope")
            .unwrap_err()
            .to_string()
            .contains("no table")
    );
}

#[test]
fn a_preset_that_leaves_a_field_out_is_refused_naming_preset_and_field() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/learner.toml");
    let text = std::fs::read_to_string(path).unwrap();
    // the fast table without its gamma (the paper's 0.99 must not step in silently)
    let fast = text.find("[fast]").unwrap();
    let (head, tail) = text.split_at(fast);
    let without = format!("{head}{}", tail.replacen("gamma = 0.995\n", "", 1));
    assert_ne!(without, text, "the fast table lists gamma");
    let e = LearnerConfig::from_toml_str(&without, "fast")
        .unwrap_err()
        .to_string();
    assert!(e.contains("[fast]") && e.contains("gamma"), "{e}");
    // the other table still loads
    assert_eq!(
        LearnerConfig::from_toml_str(&without, "paper").unwrap(),
        LearnerConfig::paper()
    );
    // a field added for multi-process training is required of a preset too
    let without = text.replacen("weights_every = 200\n", "", 1);
    let e = LearnerConfig::from_toml_str(&without, "paper")
        .unwrap_err()
        .to_string();
    assert!(e.contains("[paper]") && e.contains("weights_every"), "{e}");
}

#[test]
fn configurations_saved_before_multi_process_training_still_load() {
    // run.json and policy.json of older runs have no weights_every / max_update_ratio
    let mut v = serde_json::to_value(LearnerConfig::fast()).unwrap();
    let m = v.as_object_mut().unwrap();
    m.remove("weights_every");
    m.remove("max_update_ratio");
    let old: LearnerConfig = serde_json::from_value(v.clone()).unwrap();
    assert_eq!(old.weights_every, LearnerConfig::paper().weights_every);
    assert_eq!(old.gamma, LearnerConfig::fast().gamma);
    // any other missing field is refused
    v.as_object_mut().unwrap().remove("gamma");
    let e = serde_json::from_value::<LearnerConfig>(v).unwrap_err();
    assert!(e.to_string().contains("gamma"), "{e}");
}

fn small_cfg() -> LearnerConfig {
    LearnerConfig {
        learning_starts: 300,
        batch_size: 64,
        actor_hidden: vec![32, 32],
        critic_hidden: vec![32, 32],
        num_envs: 4,
        train_episode_steps: 100,
        eval_every: 0,
        eval_episodes: 8,
        checkpoint_every: 0,
        ..LearnerConfig::fast()
    }
}

fn probe(policy: &Policy) -> (Vec<f32>, Vec<f32>) {
    let goals = [[1.0, 2.0], [-3.0, -3.5], [4.0, 0.0]];
    let obs = [[-4.0, 4.0, 0.3, -0.2]];
    let out = policy.forward(&obs, &goals);
    let mut a: Vec<f32> = out
        .iter()
        .flat_map(|o| [o.mean[0], o.mean[1], o.log_std[0], o.log_std[1]])
        .collect();
    a.extend(policy.log_likelihood(&obs[0], &[0.2, -0.5], &goals));
    (a, policy.value(&obs, &goals))
}

#[test]
fn policy_save_load_round_trip_gives_identical_outputs() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let mut t = Trainer::new(small_cfg(), maze, EnvConfig::default(), 9).unwrap();
    t.run_updates(50, &mut |_| {}).unwrap();
    let tmp = tempfile::Builder::new()
        .prefix("gdgr_learn_policy_")
        .tempdir()
        .unwrap();
    let dir = tmp.path().join("policy");
    t.export_policy(&dir, None).unwrap();
    let (loaded, meta) = Policy::load(&dir).unwrap();
    assert_eq!(probe(&t.policy()), probe(&loaded));
    assert_eq!(meta.updates, 50);
    assert_eq!(meta.map, "four_rooms");
    meta.check_matches(&Maze::builtin("four_rooms").unwrap(), &EnvConfig::default())
        .unwrap();
    assert!(
        meta.check_matches(&Maze::builtin("empty").unwrap(), &EnvConfig::default())
            .is_err()
    );
}

#[test]
fn training_is_deterministic_and_checkpoints_resume_exactly() {
    let maze = Maze::builtin("four_rooms").unwrap();
    let run = |dir: Option<&std::path::Path>| {
        let mut t = Trainer::new(small_cfg(), maze.clone(), EnvConfig::default(), 4).unwrap();
        if let Some(d) = dir {
            t = t.with_run_dir(d).unwrap();
        }
        t.run_updates(60, &mut |_| {}).unwrap();
        t
    };
    let a = run(None);
    let b = run(None);
    assert_eq!(
        probe(&a.policy()),
        probe(&b.policy()),
        "same seed, same result"
    );

    let tmp = tempfile::Builder::new()
        .prefix("gdgr_learn_ckpt_")
        .tempdir()
        .unwrap();
    let dir = tmp.path().join("run");
    let c = run(Some(&dir));
    c.checkpoint().unwrap();
    let mut r = Trainer::resume(&dir).unwrap();
    assert_eq!(r.updates(), 60);
    assert_eq!(
        probe(&r.policy()),
        probe(&c.policy()),
        "resumed weights identical"
    );
    assert_eq!(r.sac.log_alpha, c.sac.log_alpha);
    // the resumed run keeps training (after refilling its buffer)
    r.run_updates(10, &mut |_| {}).unwrap();
    assert_eq!(r.updates(), 70);
    assert!(r.buffer_len() >= 300);
}

#[test]
fn optimizer_state_survives_checkpoint() {
    // The same batch applied to a trainer and to its saved-and-loaded copy must give identical
    // weights: actor, critics, targets, both Adam states and alpha all round-trip.
    let maze = Maze::builtin("empty").unwrap();
    let mut t = Trainer::new(small_cfg(), maze, EnvConfig::default(), 21).unwrap();
    t.run_updates(30, &mut |_| {}).unwrap();
    let tmp = tempfile::Builder::new()
        .prefix("gdgr_learn_opt_")
        .tempdir()
        .unwrap();
    let dir = tmp.path().join("trainer");
    t.save(&dir).unwrap();
    let mut l = Trainer::load(&dir).unwrap();
    let scaling = t.sac.encoder.clone();
    let mut buf = HerBuffer::new(10_000, 1);
    fill_buffer(&mut buf, &mut ChaCha8Rng::seed_from_u64(1), 50);
    let mut batch = Batch::new(64, scaling.input_dim());
    buf.sample(
        &mut ChaCha8Rng::seed_from_u64(2),
        0.8,
        1,
        0.99,
        &EnvConfig::default(),
        std::slice::from_ref(&scaling),
        &mut batch,
    );
    for _ in 0..3 {
        t.sac
            .update(&batch, &mut ChaCha8Rng::seed_from_u64(3), false);
        l.sac
            .update(&batch, &mut ChaCha8Rng::seed_from_u64(3), false);
    }
    assert_eq!(probe(&t.policy()), probe(&l.policy()));
    assert_eq!(t.sac.log_alpha, l.sac.log_alpha);
}

#[test]
fn n_step_returns_sum_recomputed_rewards_within_the_episode() {
    // One straight episode along x: positions 0.0, 0.1, ..., goal far away except one reachable.
    let env = EnvConfig::default();
    let scaling = InputScaling {
        position_scale: 5.5,
        velocity_scale: 5.0,
        relative_goal: false,
    };
    let mut buf = HerBuffer::new(1000, 1);
    let len = 30;
    for t in 0..len {
        let x = t as f32 * 0.1;
        buf.push(
            0,
            EnvTransition {
                obs: [x, 0.0, 1.0, 0.0],
                action: [1.0, 0.0],
                next_obs: [x + 0.1, 0.0, 1.0, 0.0],
                desired_goal: [4.0, 4.0],
            },
        );
    }
    buf.end_episode(0);
    let gamma = 0.9f32;
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut batch = Batch::new(2000, scaling.input_dim());
    buf.sample(&mut rng, 0.8, 5, gamma, &env, &[scaling.into()], &mut batch);
    for i in 0..batch.size {
        let t = batch.index[i] as usize;
        let g = batch.goal[i];
        // reference: walk up to 5 steps, stop at success or episode end
        let (mut ret, mut disc, mut terminal, mut last) = (0.0f32, 1.0f32, false, t);
        for k in t..(t + 5).min(len) {
            let nx = (k as f32 + 1.0) * 0.1;
            let r = env.reward(((nx - g[0]).powi(2) + g[1].powi(2)).sqrt());
            ret += disc * r;
            disc *= gamma;
            last = k;
            if r == 0.0 {
                terminal = true;
                break;
            }
        }
        assert!(
            (batch.reward[i] - ret).abs() < 1e-5,
            "t {t}: {} vs {ret}",
            batch.reward[i]
        );
        assert_eq!(batch.discount[i], if terminal { 0.0 } else { disc });
        // bootstrap state: next obs of the last summed step
        let want_x = (last as f32 + 1.0) * 0.1 / 5.5;
        assert!((batch.next_input[i * 6] - want_x).abs() < 1e-6);
    }
}

/// Behaviour cloning fits the actor to another agent's actions: the demonstrated actions'
/// log-likelihood under the policy rises, on rows held out of the fit too; bad input is refused.
#[test]
fn behaviour_cloning_raises_the_likelihood_of_the_demonstrated_actions() {
    use gdgr_learn::bc::{BcConfig, DemoStep, behaviour_clone};
    let maze = Maze::builtin("four_rooms").unwrap();
    let mut t = Trainer::new(small_cfg(), maze, EnvConfig::default(), 9).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    // another agent: heads straight for the goal at 60% throttle, whatever the walls
    let mut step = || {
        let obs: [f32; 4] = [
            rng.random_range(-4.0..4.0),
            rng.random_range(-4.0..4.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ];
        let goal: [f32; 2] = [rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0)];
        let (dx, dy): (f32, f32) = (goal[0] - obs[0], goal[1] - obs[1]);
        let n = dx.hypot(dy).max(1e-3);
        DemoStep {
            obs,
            goal,
            action: [0.6 * dx / n, 0.6 * dy / n],
        }
    };
    let fit: Vec<DemoStep> = (0..2000).map(|_| step()).collect();
    let held: Vec<DemoStep> = (0..300).map(|_| step()).collect();
    let mean_ll = |p: &Policy, rows: &[DemoStep]| {
        rows.iter()
            .map(|d| p.log_likelihood(&d.obs, &d.action, &[d.goal])[0] as f64)
            .sum::<f64>()
            / rows.len() as f64
    };
    let (before_fit, before_held) = (mean_ll(&t.policy(), &fit), mean_ll(&t.policy(), &held));
    let cfg = BcConfig {
        steps: 300,
        batch_size: 128,
        learning_rate: 1e-3,
        seed: 2,
    };
    let curve = behaviour_clone(&mut t.sac, &fit, &cfg).unwrap();
    let (after_fit, after_held) = (mean_ll(&t.policy(), &fit), mean_ll(&t.policy(), &held));
    assert!(
        curve.last().unwrap() < curve.first().unwrap(),
        "loss {curve:?}"
    );
    assert!(
        after_fit > before_fit + 1.0,
        "fit rows: {before_fit} -> {after_fit}"
    );
    assert!(
        after_held > before_held + 1.0,
        "held-out rows: {before_held} -> {after_held}"
    );

    assert!(behaviour_clone(&mut t.sac, &[], &cfg).is_err());
    let mut nan = fit[0];
    nan.action[1] = f32::NAN;
    assert!(behaviour_clone(&mut t.sac, &[nan], &cfg).is_err());
}

#[test]
fn the_host_actor_computes_what_the_burn_actor_does() {
    // The shipped policy and a fresh random one: every output within float rounding.
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let (shipped, _) = Policy::load(root.join("policies/four_rooms")).unwrap();
    let cfg = LearnerConfig::default();
    let fresh = Policy::init(&cfg, shipped.encoder.clone(), 3);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for policy in [&shipped, &fresh] {
        let host = gdgr_learn::host_actor::HostActor::new(&policy.actor);
        assert_eq!(host.input_dim(), policy.encoder.input_dim());
        for rows in [1usize, 10, 26, 33] {
            let obs = [
                rng.random_range(-4.0..4.0),
                rng.random_range(-4.0..4.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
            ];
            let goals: Vec<[f32; 2]> = (0..rows)
                .map(|_| [rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0)])
                .collect();
            let a = policy.forward(&[obs], &goals);
            let b = policy.forward_host(&host, &[obs], &goals);
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                for (u, v) in x
                    .mean
                    .iter()
                    .chain(&x.log_std)
                    .zip(y.mean.iter().chain(&y.log_std))
                {
                    assert!(
                        (u - v).abs() <= 1e-4 * (1.0 + u.abs()),
                        "{u} vs {v} ({rows} rows)"
                    );
                }
            }
        }
    }
}
