//! Soft Actor-Critic, one gradient update read top to bottom ([`Sac::update`]).
//!
//! - twin Q networks (one ensemble module) and their Polyak-averaged targets;
//! - tanh-squashed Gaussian actor, reparameterised, log-prob with the exact tanh correction;
//! - automatic entropy tuning of alpha = exp(log_alpha) towards `target_entropy`.
//!
//! The order is stable-baselines3's: critic step, then actor step against the updated critics,
//! then alpha (from the log-probs of that actor pass), then the target update. Targets live on the
//! plain (non-autodiff) device; all noise is drawn on the host from a seeded ChaCha stream.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use gdgr_core::consts::ACT_DIM;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::config::LearnerConfig;
use crate::dist::{noise_constant, sample_tensor, split_head};
use crate::encoder::Encoder;
use crate::her::Batch;
use crate::nets::{Actor, Critic};

/// Adam on one scalar (the entropy coefficient's log), torch's defaults (betas 0.9/0.999, eps 1e-8).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ScalarAdam {
    pub m: f64,
    pub v: f64,
    pub t: u64,
}

impl ScalarAdam {
    /// One step on `x` with gradient `g`; returns the new value.
    pub fn step(&mut self, x: f64, g: f64, lr: f64) -> f64 {
        const B1: f64 = 0.9;
        const B2: f64 = 0.999;
        self.t += 1;
        self.m = B1 * self.m + (1.0 - B1) * g;
        self.v = B2 * self.v + (1.0 - B2) * g * g;
        let mh = self.m / (1.0 - B1.powi(self.t as i32));
        let vh = self.v / (1.0 - B2.powi(self.t as i32));
        x - lr * mh / (vh.sqrt() + 1e-8)
    }
}

/// Losses and statistics of one update.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    pub critic_loss: f32,
    pub actor_loss: f32,
    pub alpha: f32,
    pub entropy: f32,
    pub mean_q: f32,
}

/// Collects every float parameter of a module, flattened, in visiting order.
struct Collect(Vec<Tensor<1>>);
impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val().inner();
        let n = t.shape().num_elements();
        self.0.push(t.reshape([n]));
    }
}

/// Polyak averaging: target <- tau * online + (1 - tau) * target, parameter by parameter.
pub struct Polyak {
    online: std::vec::IntoIter<Tensor<1>>,
    tau: f32,
}
impl ModuleMapper for Polyak {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let online = self
            .online
            .next()
            .expect("online and target modules have the same parameters");
        let tau = self.tau;
        param.map(|target| {
            let shape = target.shape();
            target.mul_scalar(1.0 - tau) + online.reshape(shape).mul_scalar(tau)
        })
    }
}

/// `target <- tau * online + (1 - tau) * target`.
pub fn polyak_update<M: Module>(target: M, online: &M, tau: f32) -> M {
    let mut c = Collect(Vec::new());
    online.visit(&mut c);
    target.map(&mut Polyak {
        online: c.0.into_iter(),
        tau,
    })
}

/// Host vector -> tensor.
pub(crate) fn tensor2(data: &[f32], shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(data.to_vec(), shape), device)
}

/// Tensor -> host vector.
pub(crate) fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().expect("f32 tensor")
}

/// The SAC learner state.
pub struct Sac {
    pub cfg: LearnerConfig,
    pub encoder: Encoder,
    /// Autodiff device (training).
    pub device: Device,
    /// Plain device (targets, inference).
    pub plain: Device,
    pub actor: Actor,
    pub critic: Critic,
    pub critic_target: Critic,
    pub actor_opt: ModuleOptimizer,
    pub critic_opt: ModuleOptimizer,
    pub log_alpha: f64,
    pub alpha_opt: ScalarAdam,
    /// Gradient updates done.
    pub updates: u64,
    /// Seconds spent in each phase of `update` (target, critic, actor, alpha, polyak), summed.
    pub phase_secs: [f64; 5],
    noise: Vec<f32>,
    noise_const: Vec<f32>,
}

impl Sac {
    /// Fresh networks initialised from `rng`.
    pub fn new(cfg: &LearnerConfig, encoder: Encoder, rng: &mut ChaCha8Rng) -> Self {
        let plain = Device::flex();
        let device = plain.clone().autodiff();
        let d = encoder.input_dim();
        let actor = Actor::new(d, &cfg.actor_hidden, rng, &device);
        let critic = Critic::new(d, &cfg.critic_hidden, rng, &device);
        let critic_target = critic.valid();
        let adam = AdamConfig::new().with_epsilon(1e-8);
        Self {
            cfg: cfg.clone(),
            encoder,
            device,
            plain,
            actor,
            critic,
            critic_target,
            actor_opt: adam.init(),
            critic_opt: adam.init(),
            log_alpha: (cfg.init_alpha as f64).ln(),
            alpha_opt: ScalarAdam::default(),
            updates: 0,
            phase_secs: [0.0; 5],
            noise: Vec::new(),
            noise_const: Vec::new(),
        }
    }

    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp() as f32
    }

    /// Standard normal noise `[b, 2]` and its log-density constants `[b, 1]` as tensors.
    fn noise_tensors(
        &mut self,
        rng: &mut impl Rng,
        b: usize,
        device: &Device,
    ) -> (Tensor<2>, Tensor<2>) {
        self.noise.clear();
        self.noise_const.clear();
        for _ in 0..b {
            let e0: f32 = rng.sample(StandardNormal);
            let e1: f32 = rng.sample(StandardNormal);
            self.noise.push(e0);
            self.noise.push(e1);
            self.noise_const.push(noise_constant(&[e0, e1]));
        }
        (
            tensor2(&self.noise, [b, ACT_DIM], device),
            tensor2(&self.noise_const, [b, 1], device),
        )
    }

    /// One SAC gradient update on `batch`; `with_stats` reads the losses back (a few host syncs).
    pub fn update(&mut self, batch: &Batch, rng: &mut impl Rng, with_stats: bool) -> UpdateStats {
        let b = batch.size;
        let d = batch.input_dim;
        let cfg = self.cfg.clone();
        let (lr, tau) = (cfg.learning_rate, cfg.tau);
        let (ls_min, ls_max) = (cfg.log_std_min, cfg.log_std_max);
        let alpha = self.alpha();
        let plain = self.plain.clone();
        let device = self.device.clone();

        let mut clock = std::time::Instant::now();
        let mut lap = |phase: usize, secs: &mut [f64; 5]| {
            let now = std::time::Instant::now();
            secs[phase] += (now - clock).as_secs_f64();
            clock = now;
        };
        // ---- 1. TD target (no gradients): y = r + gamma^n (1 - done) (min_e Q'_e(s', a') - alpha log pi(a'|s'))
        let next_x = tensor2(&batch.next_input, [b, d], &plain);
        let (eps, eps_c) = self.noise_tensors(rng, b, &plain);
        let (mean, log_std) =
            split_head(self.actor.valid().forward(next_x.clone()), ls_min, ls_max);
        let (next_a, next_logp) = sample_tensor(mean, log_std, eps, eps_c);
        let next_q = self
            .critic_target
            .forward_min(Tensor::cat(vec![next_x, next_a], 1));
        let reward = tensor2(&batch.reward, [b, 1], &plain);
        let discount = tensor2(&batch.discount, [b, 1], &plain); // gamma^n (1 - done)
        let mut y = reward + discount * (next_q - next_logp.mul_scalar(alpha));
        if cfg.clip_target {
            y = y.clamp(-1.0 / (1.0 - cfg.gamma), 0.0);
        }
        let y = y.autodiff();
        lap(0, &mut self.phase_secs);

        // ---- 2. Critic step: minimise mean_e mean_b (Q_e(s, a) - y)^2 (= SB3's 0.5 * sum of MSEs)
        let xa = tensor2(&batch.input_action, [b, d + ACT_DIM], &device);
        let q = self.critic.forward(xa); // [E, B, 1]
        let critic_loss = (q.clone() - y.unsqueeze::<3>()).square().mean();
        let stats_q = with_stats.then(|| q.inner().mean());
        let stats_critic = with_stats.then(|| critic_loss.clone().inner());
        let grads = GradientsParams::from_grads(critic_loss.backward(), &self.critic);
        self.critic = self.critic_opt.step(lr, self.critic.clone(), grads);
        lap(1, &mut self.phase_secs);

        // ---- 3. Actor step: minimise mean_b (alpha log pi(a~|s) - min_e Q_e(s, a~)), a~ reparameterised
        let x = tensor2(&batch.input, [b, d], &device);
        let (eps, eps_c) = self.noise_tensors(rng, b, &device);
        let (mean, log_std) = split_head(self.actor.forward(x.clone()), ls_min, ls_max);
        let (a, logp) = sample_tensor(mean, log_std, eps, eps_c);
        let q_pi = self
            .critic
            .clone()
            .no_grad()
            .forward_min(Tensor::cat(vec![x, a], 1));
        let actor_loss = (logp.clone().mul_scalar(alpha) - q_pi).mean();
        let stats_actor = with_stats.then(|| actor_loss.clone().inner());
        let grads = GradientsParams::from_grads(actor_loss.backward(), &self.actor);
        self.actor = self.actor_opt.step(lr, self.actor.clone(), grads);
        lap(2, &mut self.phase_secs);

        // ---- 4. Entropy coefficient: minimise -log_alpha * (log pi + target_entropy) (mean over b)
        let mean_logp = logp.inner().mean().into_scalar::<f32>() as f64;
        let grad_log_alpha = -(mean_logp + cfg.target_entropy as f64);
        self.log_alpha = self.alpha_opt.step(self.log_alpha, grad_log_alpha, lr);
        lap(3, &mut self.phase_secs);

        // ---- 5. Target critics: Polyak average
        self.critic_target = polyak_update(self.critic_target.clone(), &self.critic, tau);
        lap(4, &mut self.phase_secs);

        self.updates += 1;
        UpdateStats {
            critic_loss: stats_critic
                .map(|t| t.into_scalar::<f32>())
                .unwrap_or(f32::NAN),
            actor_loss: stats_actor
                .map(|t| t.into_scalar::<f32>())
                .unwrap_or(f32::NAN),
            alpha,
            entropy: -mean_logp as f32,
            mean_q: stats_q.map(|t| t.into_scalar::<f32>()).unwrap_or(f32::NAN),
        }
    }
}
