//! The networks: a tanh-Gaussian actor MLP and twin critic MLPs fused into one ensemble network.
//!
//! Inputs are scaled by a fixed rule ([`InputScaling`]): positions and goals divided by the map's
//! half size (so the maze spans [-1, 1]), velocities by the velocity limit (5 m/s). Optionally
//! the goal offset (goal - position) is appended, scaled the same way.
//!
//! Weights and biases start as PyTorch's `nn.Linear` default, U(-1/sqrt(fan_in), 1/sqrt(fan_in)),
//! drawn from our own seeded ChaCha stream, so initialisation never touches burn's global RNG.
//!
//! The twin critics are one module whose layers hold `[2, in, out]` weights: one batched matmul
//! evaluates both Q networks (and the flex backend spreads the two over two cores).

use burn::module::{Module, Param};
use burn::tensor::module::linear;
use burn::tensor::{Device, Tensor, TensorData};
use gdgr_core::Maze;
use gdgr_core::consts::{ACT_DIM, CELL_SIZE, GOAL_DIM, OBS_DIM, VELOCITY_LIMIT};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Number of Q networks in the critic ensemble (clipped double Q).
pub const N_CRITICS: usize = 2;

/// The fixed input scaling of every network.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InputScaling {
    /// Positions and goals are divided by this, metres (the map's half size).
    pub position_scale: f32,
    /// Velocities are divided by this, m/s.
    pub velocity_scale: f32,
    /// Append (goal - position) / position_scale.
    pub relative_goal: bool,
}

impl InputScaling {
    /// The scaling for a maze: half of its larger side, and the velocity limit.
    pub fn for_maze(maze: &Maze, relative_goal: bool) -> Self {
        let half = 0.5 * CELL_SIZE * maze.width().max(maze.height()) as f32;
        Self {
            position_scale: half,
            velocity_scale: VELOCITY_LIMIT,
            relative_goal,
        }
    }

    /// Width of the policy input: observation (4) + goal (2) [+ goal offset (2)].
    pub fn input_dim(&self) -> usize {
        OBS_DIM + GOAL_DIM + if self.relative_goal { GOAL_DIM } else { 0 }
    }

    /// Writes the scaled features of (observation, goal) into `out` (length `input_dim()`).
    #[inline]
    pub fn write(&self, obs: &[f32; OBS_DIM], goal: &[f32; GOAL_DIM], out: &mut [f32]) {
        let p = 1.0 / self.position_scale;
        let v = 1.0 / self.velocity_scale;
        out[0] = obs[0] * p;
        out[1] = obs[1] * p;
        out[2] = obs[2] * v;
        out[3] = obs[3] * v;
        out[4] = goal[0] * p;
        out[5] = goal[1] * p;
        if self.relative_goal {
            out[6] = (goal[0] - obs[0]) * p;
            out[7] = (goal[1] - obs[1]) * p;
        }
    }
}

fn uniform_vec(rng: &mut impl Rng, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}

/// A fully connected layer `y = x W + b` with W `[in, out]`.
#[derive(Module, Debug)]
pub struct Dense {
    pub weight: Param<Tensor<2>>,
    pub bias: Param<Tensor<1>>,
}

impl Dense {
    /// PyTorch-default initialisation from `rng`.
    pub fn new(d_in: usize, d_out: usize, rng: &mut impl Rng, device: &Device) -> Self {
        let bound = 1.0 / (d_in as f32).sqrt();
        let w = uniform_vec(rng, d_in * d_out, bound);
        let b = uniform_vec(rng, d_out, bound);
        Self {
            weight: Param::from_data(TensorData::new(w, [d_in, d_out]), device),
            bias: Param::from_data(TensorData::new(b, [d_out]), device),
        }
    }

    /// All-zero weights: a template for a load to overwrite (no random stream drawn).
    pub fn zeros(d_in: usize, d_out: usize, device: &Device) -> Self {
        Self {
            weight: Param::from_data(
                TensorData::new(vec![0.0f32; d_in * d_out], [d_in, d_out]),
                device,
            ),
            bias: Param::from_data(TensorData::new(vec![0.0f32; d_out], [d_out]), device),
        }
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        linear(x, self.weight.val(), Some(self.bias.val()))
    }
}

/// `N_CRITICS` fully connected layers evaluated as one batched matmul: W `[E, in, out]`.
#[derive(Module, Debug)]
pub struct EnsembleDense {
    pub weight: Param<Tensor<3>>,
    pub bias: Param<Tensor<3>>,
}

impl EnsembleDense {
    /// PyTorch-default initialisation of each member from `rng`.
    pub fn new(
        members: usize,
        d_in: usize,
        d_out: usize,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let bound = 1.0 / (d_in as f32).sqrt();
        let w = uniform_vec(rng, members * d_in * d_out, bound);
        let b = uniform_vec(rng, members * d_out, bound);
        Self {
            weight: Param::from_data(TensorData::new(w, [members, d_in, d_out]), device),
            bias: Param::from_data(TensorData::new(b, [members, 1, d_out]), device),
        }
    }

    /// All-zero weights: a template for a load to overwrite (no random stream drawn).
    pub fn zeros(members: usize, d_in: usize, d_out: usize, device: &Device) -> Self {
        let w = vec![0.0f32; members * d_in * d_out];
        Self {
            weight: Param::from_data(TensorData::new(w, [members, d_in, d_out]), device),
            bias: Param::from_data(
                TensorData::new(vec![0.0f32; members * d_out], [members, 1, d_out]),
                device,
            ),
        }
    }

    /// `x` is `[E, B, in]` or `[1, B, in]` (shared by all members); returns `[E, B, out]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        x.matmul(self.weight.val()) + self.bias.val()
    }
}

/// The actor: MLP -> (mean, raw log std) of a Gaussian over pre-tanh actions.
#[derive(Module, Debug)]
pub struct Actor {
    pub hidden: Vec<Dense>,
    /// Outputs `[mean (2), log_std (2)]`.
    pub head: Dense,
}

impl Actor {
    pub fn new(d_in: usize, hidden: &[usize], rng: &mut impl Rng, device: &Device) -> Self {
        Self::build(d_in, hidden, |i, o| Dense::new(i, o, rng, device))
    }

    /// All-zero weights: a template for a load to overwrite.
    pub fn zeros(d_in: usize, hidden: &[usize], device: &Device) -> Self {
        Self::build(d_in, hidden, |i, o| Dense::zeros(i, o, device))
    }

    /// The hidden layers then the head, each from `layer(in, out)` (in that order).
    fn build(d_in: usize, hidden: &[usize], mut layer: impl FnMut(usize, usize) -> Dense) -> Self {
        let mut layers = Vec::new();
        let mut d = d_in;
        for &h in hidden {
            layers.push(layer(d, h));
            d = h;
        }
        Self {
            hidden: layers,
            head: layer(d, 2 * ACT_DIM),
        }
    }

    /// `x` `[B, input_dim]` -> `[B, 4]` = `[mean, log_std (unclamped)]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let mut h = x;
        for layer in &self.hidden {
            h = burn::tensor::activation::relu(layer.forward(h));
        }
        self.head.forward(h)
    }
}

/// Twin Q networks Q_e(s, g, a), e = 0, 1, as one ensemble module.
#[derive(Module, Debug)]
pub struct Critic {
    pub hidden: Vec<EnsembleDense>,
    pub head: EnsembleDense,
}

impl Critic {
    /// `d_in` is the policy input width; the action is appended to it.
    pub fn new(d_in: usize, hidden: &[usize], rng: &mut impl Rng, device: &Device) -> Self {
        Self::build(d_in, hidden, |i, o| {
            EnsembleDense::new(N_CRITICS, i, o, rng, device)
        })
    }

    /// All-zero weights: a template for a load to overwrite.
    pub fn zeros(d_in: usize, hidden: &[usize], device: &Device) -> Self {
        Self::build(d_in, hidden, |i, o| {
            EnsembleDense::zeros(N_CRITICS, i, o, device)
        })
    }

    /// The hidden layers then the head, each from `layer(in, out)` (in that order).
    fn build(
        d_in: usize,
        hidden: &[usize],
        mut layer: impl FnMut(usize, usize) -> EnsembleDense,
    ) -> Self {
        let mut layers = Vec::new();
        let mut d = d_in + ACT_DIM;
        for &h in hidden {
            layers.push(layer(d, h));
            d = h;
        }
        Self {
            hidden: layers,
            head: layer(d, 1),
        }
    }

    /// `xa` `[B, input_dim + 2]` (features then action) -> `[E, B, 1]`.
    pub fn forward(&self, xa: Tensor<2>) -> Tensor<3> {
        let mut h: Tensor<3> = xa.unsqueeze::<3>();
        for layer in &self.hidden {
            h = burn::tensor::activation::relu(layer.forward(h));
        }
        self.head.forward(h)
    }

    /// min over the ensemble: `[B, 1]`.
    pub fn forward_min(&self, xa: Tensor<2>) -> Tensor<2> {
        let q = self.forward(xa);
        let [_, b, _] = q.dims();
        q.min_dim(0).reshape([b, 1])
    }
}
