//! The trained goal-conditioned policy for inference (plain, non-autodiff flex device).
//!
//! Everything here is batched over goals: one forward pass scores one observation against many
//! candidate goals (or many (observation, goal) pairs), which is what the recognizer needs.
//!
//! Saved as `actor.bpk` + `critic.bpk` (burnpack) + `policy.json` ([`PolicyMeta`]).

use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;
use gdgr_core::consts::{ACT_DIM, GOAL_DIM, OBS_DIM};
use gdgr_core::{EnvConfig, Maze};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::LearnerConfig;
pub use crate::dist::ActorOut;
use crate::encoder::{Encoder, InputKind};
use crate::error::{LearnError, Result, io_err};
use crate::eval::EvalReport;
use crate::host_actor::HostActor;
use crate::nets::{Actor, Critic, InputScaling, N_CRITICS};
use crate::sac::{tensor2, to_vec};

/// Metadata written next to the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyMeta {
    /// Format version of this file.
    pub format: u32,
    /// Maze name.
    pub map: String,
    /// The maze grid as ASCII (`#` wall, `.` free).
    pub maze_ascii: String,
    /// `gdgr_core::dynamics_hash(maze, env)` as 16 hex digits.
    pub dynamics_hash: String,
    /// Environment settings trained with (evaluation limits).
    pub env: EnvConfig,
    pub config: LearnerConfig,
    /// The global input's scaling (what `config.input = "global"` reads; a local policy keeps
    /// the scaling of its first maze here, unused).
    pub scaling: InputScaling,
    pub seed: u64,
    /// Threads of the flex backend (results are reproducible per seed and thread count).
    pub threads: usize,
    pub git_commit: Option<String>,
    /// The command line that produced it, if given.
    pub command: Option<String>,
    pub updates: u64,
    pub env_steps: u64,
    /// Training wall time, seconds (summed over resumes).
    pub wall_secs: f64,
    /// Entropy coefficient at save time.
    pub alpha: f32,
    pub evaluation: Option<EvalReport>,
    /// Seconds since the Unix epoch at save time.
    pub saved_unix: u64,
}

pub const POLICY_FORMAT: u32 = 1;

impl PolicyMeta {
    /// Checks the policy was made for this maze and environment (same dynamics hash).
    pub fn check_matches(&self, maze: &Maze, env: &EnvConfig) -> Result<()> {
        let h = format!("{:016x}", gdgr_core::dynamics_hash(maze, env));
        if h != self.dynamics_hash {
            return Err(LearnError::Checkpoint(format!(
                "policy was trained for dynamics {} (map {}), not {h} (map {})",
                self.dynamics_hash,
                self.map,
                maze.name()
            )));
        }
        Ok(())
    }

    /// The encoder this policy was trained with, for the maze this metadata names: global with
    /// its saved scaling, or local (`config.input`) over `maze_ascii`'s walls and paths. To act in
    /// another maze, rebind it with [`Encoder::for_maze`] ([`Policy::for_maze`]).
    pub fn encoder(&self) -> Result<Encoder> {
        match self.config.input {
            InputKind::Global => Ok(Encoder::Global(self.scaling)),
            InputKind::Local => {
                let maze = Maze::parse(&self.map, &self.maze_ascii).map_err(|e| {
                    LearnError::Checkpoint(format!(
                        "a local-input policy needs its maze: map {:?}: {e}",
                        self.map
                    ))
                })?;
                Ok(Encoder::for_config(&self.config, &maze))
            }
        }
    }
}

/// Inference copy of actor and critics.
#[derive(Debug, Clone)]
pub struct Policy {
    pub actor: Actor,
    pub critic: Critic,
    /// The policy input, bound to the maze the policy acts in.
    pub encoder: Encoder,
    pub log_std_min: f32,
    pub log_std_max: f32,
    pub device: Device,
}

impl Policy {
    /// Fresh random networks (for tests).
    pub fn init(cfg: &LearnerConfig, encoder: impl Into<Encoder>, seed: u64) -> Self {
        let encoder = encoder.into();
        let device = Device::flex();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let d = encoder.input_dim();
        let actor = Actor::new(d, &cfg.actor_hidden, &mut rng, &device);
        let critic = Critic::new(d, &cfg.critic_hidden, &mut rng, &device);
        Self::with_nets(cfg, encoder, actor, critic, device)
    }

    /// The same networks acting in `maze`: a global policy is unchanged, a local one reads
    /// `maze`'s walls and shortest paths ([`Encoder::for_maze`]).
    pub fn for_maze(&self, maze: &Maze) -> Self {
        Self {
            encoder: self.encoder.for_maze(maze),
            ..self.clone()
        }
    }

    /// Networks of `cfg`'s shapes with all-zero weights: the template a load overwrites
    /// (every weight must be in the file), without drawing random ones first.
    fn template(cfg: &LearnerConfig, encoder: Encoder) -> Self {
        let device = Device::flex();
        let d = encoder.input_dim();
        let actor = Actor::zeros(d, &cfg.actor_hidden, &device);
        let critic = Critic::zeros(d, &cfg.critic_hidden, &device);
        Self::with_nets(cfg, encoder, actor, critic, device)
    }

    fn with_nets(
        cfg: &LearnerConfig,
        encoder: Encoder,
        actor: Actor,
        critic: Critic,
        device: Device,
    ) -> Self {
        Self {
            actor,
            critic,
            encoder,
            log_std_min: cfg.log_std_min,
            log_std_max: cfg.log_std_max,
            device,
        }
    }

    /// Features for (obs, goal) pairs: `obs.len()` is `goals.len()` or 1 (broadcast).
    fn features(&self, obs: &[[f32; OBS_DIM]], goals: &[[f32; GOAL_DIM]]) -> Vec<f32> {
        assert!(
            obs.len() == goals.len() || obs.len() == 1,
            "obs must be one or one per goal"
        );
        let d = self.encoder.input_dim();
        let mut x = vec![0.0; goals.len() * d];
        for (i, g) in goals.iter().enumerate() {
            let o = if obs.len() == 1 { &obs[0] } else { &obs[i] };
            self.encoder.write(o, g, &mut x[i * d..(i + 1) * d]);
        }
        x
    }

    /// Batched actor forward: (mean, log_std) for each (obs, goal); `obs` is one or one per goal.
    pub fn forward(&self, obs: &[[f32; OBS_DIM]], goals: &[[f32; GOAL_DIM]]) -> Vec<ActorOut> {
        let n = goals.len();
        if n == 0 {
            return Vec::new();
        }
        let d = self.encoder.input_dim();
        let x = tensor2(&self.features(obs, goals), [n, d], &self.device);
        self.actor_outs(&to_vec(self.actor.forward(x)), n)
    }

    /// [`Policy::forward`] through `host`, a [`HostActor`] snapshot of this policy's actor (the
    /// same numbers up to float rounding, without burn's per-operation cost).
    pub fn forward_host(
        &self,
        host: &HostActor,
        obs: &[[f32; OBS_DIM]],
        goals: &[[f32; GOAL_DIM]],
    ) -> Vec<ActorOut> {
        let n = goals.len();
        if n == 0 {
            return Vec::new();
        }
        self.actor_outs(&host.forward(&self.features(obs, goals), n), n)
    }

    /// `[mean, raw log_std]` rows -> outputs with the log std clamped.
    fn actor_outs(&self, out: &[f32], n: usize) -> Vec<ActorOut> {
        let outs: Vec<ActorOut> = ActorOut::rows(out, self.log_std_min, self.log_std_max).collect();
        debug_assert_eq!(outs.len(), n, "one actor output row per goal");
        outs
    }

    /// Deterministic actions tanh(mean) for each (obs, goal).
    pub fn act(&self, obs: &[[f32; OBS_DIM]], goals: &[[f32; GOAL_DIM]]) -> Vec<[f32; ACT_DIM]> {
        self.forward(obs, goals)
            .into_iter()
            .map(|o| o.deterministic())
            .collect()
    }

    /// log pi(action | obs, g) under the tanh-squashed Gaussian for every goal g.
    pub fn log_likelihood(
        &self,
        obs: &[f32; OBS_DIM],
        action: &[f32; ACT_DIM],
        goals: &[[f32; GOAL_DIM]],
    ) -> Vec<f32> {
        self.forward(&[*obs], goals)
            .into_iter()
            .map(|o| o.log_prob(*action))
            .collect()
    }

    /// Both critics Q_e(obs, g, a) for each (obs, goal, action); `obs`/`actions` one or one per goal.
    pub fn q_values(
        &self,
        obs: &[[f32; OBS_DIM]],
        actions: &[[f32; ACT_DIM]],
        goals: &[[f32; GOAL_DIM]],
    ) -> Vec<[f32; N_CRITICS]> {
        let n = goals.len();
        if n == 0 {
            return Vec::new();
        }
        assert!(
            actions.len() == n || actions.len() == 1,
            "actions must be one or one per goal"
        );
        let d = self.encoder.input_dim();
        let x = self.features(obs, goals);
        let mut xa = vec![0.0; n * (d + ACT_DIM)];
        for i in 0..n {
            xa[i * (d + ACT_DIM)..i * (d + ACT_DIM) + d].copy_from_slice(&x[i * d..(i + 1) * d]);
            let a = if actions.len() == 1 {
                actions[0]
            } else {
                actions[i]
            };
            xa[i * (d + ACT_DIM) + d..(i + 1) * (d + ACT_DIM)].copy_from_slice(&a);
        }
        let q = to_vec(
            self.critic
                .forward(tensor2(&xa, [n, d + ACT_DIM], &self.device)),
        ); // [E, n, 1]
        (0..n)
            .map(|i| std::array::from_fn(|e| q[e * n + i]))
            .collect()
    }

    /// min_e Q_e(obs, g, a) for each goal.
    pub fn q_min(
        &self,
        obs: &[[f32; OBS_DIM]],
        actions: &[[f32; ACT_DIM]],
        goals: &[[f32; GOAL_DIM]],
    ) -> Vec<f32> {
        self.q_values(obs, actions, goals)
            .into_iter()
            .map(|q| q.iter().copied().fold(f32::INFINITY, f32::min))
            .collect()
    }

    /// Value estimate V(obs, g) = min_e Q_e(obs, g, tanh(mean(obs, g))) for each goal: the value of
    /// acting deterministically (about -(discounted steps to the goal) with -1/0 rewards).
    pub fn value(&self, obs: &[[f32; OBS_DIM]], goals: &[[f32; GOAL_DIM]]) -> Vec<f32> {
        let a = self.act(obs, goals);
        self.q_min(obs, &a, goals)
    }

    /// Writes `actor.bpk`, `critic.bpk` and `policy.json` into `dir` (each atomically).
    pub fn save(&self, dir: impl AsRef<Path>, meta: &PolicyMeta) -> Result<()> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        save_module(self.actor.clone(), &dir.join("actor.bpk"))?;
        save_module(self.critic.clone(), &dir.join("critic.bpk"))?;
        write_json_atomic(&dir.join("policy.json"), meta)
    }

    /// Loads a policy saved by [`Policy::save`] (or exported by the trainer): reads its three
    /// files and decodes them with [`Policy::from_bytes`].
    pub fn load(dir: impl AsRef<Path>) -> Result<(Self, PolicyMeta)> {
        let dir = dir.as_ref();
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read(&path).map_err(io_err(&path))
        };
        let json = read("policy.json")?;
        let actor = read("actor.bpk")?;
        let critic = read("critic.bpk")?;
        Self::from_bytes(dir, &json, actor, critic)
    }

    /// Decodes a policy from the bytes of its `policy.json`, `actor.bpk` and `critic.bpk`: the
    /// one decoding path of [`Policy::load`] (and of `gdgr fuzz --target policy`, which feeds it
    /// damaged files from memory). `dir` only names the files in the errors.
    pub fn from_bytes(
        dir: &Path,
        json: &[u8],
        actor: Vec<u8>,
        critic: Vec<u8>,
    ) -> Result<(Self, PolicyMeta)> {
        let json_path = dir.join("policy.json");
        let meta: PolicyMeta = serde_json::from_slice(json)
            .map_err(|e| LearnError::Checkpoint(format!("{}: {e}", json_path.display())))?;
        // The settings a config file must pass (found by `gdgr fuzz --target policy`:
        // log_std_min 20 above log_std_max 2 made the first forward pass panic in clamp).
        meta.config.check().map_err(|e| {
            LearnError::Checkpoint(format!("{}: its config: {e}", json_path.display()))
        })?;
        let (actor_path, critic_path) = (dir.join("actor.bpk"), dir.join("critic.bpk"));
        check_fits(&meta.config.actor_hidden, &actor_path, actor.len())?;
        check_fits(&meta.config.critic_hidden, &critic_path, critic.len())?;
        let encoder = meta
            .encoder()
            .map_err(|e| LearnError::Checkpoint(format!("{}: {e}", json_path.display())))?;
        let template = Self::template(&meta.config, encoder);
        let actor = load_module_bytes(template.actor, actor, &actor_path)?;
        let critic = load_module_bytes(template.critic, critic, &critic_path)?;
        Ok((
            Self {
                actor,
                critic,
                ..template
            },
            meta,
        ))
    }
}

/// A weights file holds at least the weights and biases between its hidden layers (f32): checked
/// before the networks are built, so that a damaged `policy.json` (a hidden width of 10^9, found
/// by `gdgr fuzz --target policy`) is an error, not an allocation of many gigabytes that aborts
/// the process. `have`: the file's size in bytes.
fn check_fits(widths: &[usize], file: &Path, have: usize) -> Result<()> {
    let biases: u128 = widths.iter().map(|&w| w as u128).sum();
    let need = widths
        .windows(2)
        .fold(biases, |n, w| n + w[0] as u128 * w[1] as u128);
    let have = have as u128;
    if need.saturating_mul(4) > have {
        return Err(LearnError::Checkpoint(format!(
            "{}: policy.json's hidden widths {widths:?} need at least {need} f32 weights, but the \
             file has {have} bytes: policy.json does not describe this file (damaged?)",
            file.display()
        )));
    }
    Ok(())
}

/// Saves a module as burnpack through a temporary file and a rename.
pub(crate) fn save_module<M: Module>(m: M, path: &Path) -> Result<()> {
    let tmp = path.with_extension("bpk.tmp");
    m.save_file(&tmp)
        .map_err(|e| LearnError::Checkpoint(format!("{}: {e}", tmp.display())))?;
    // burnpack may append its extension; accept either name.
    let written = if tmp.exists() {
        tmp.clone()
    } else {
        tmp.with_extension("tmp.bpk")
    };
    std::fs::rename(&written, path).map_err(io_err(path))
}

/// Loads burnpack weights into `template` (its structure must match).
pub(crate) fn load_module<M: Module>(template: M, path: &Path) -> Result<M> {
    if !path.exists() {
        return Err(LearnError::Checkpoint(format!(
            "{} is missing",
            path.display()
        )));
    }
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    load_module_bytes(template, bytes, path)
}

/// Loads burnpack weights from memory into `template` (its structure must match); `path` names
/// the file they were read from in the error.
fn load_module_bytes<M: Module>(template: M, bytes: Vec<u8>, path: &Path) -> Result<M> {
    check_f32_tensors(&bytes, path)?;
    let err =
        |e: burn::store::RecordError| LearnError::Checkpoint(format!("{}: {e}", path.display()));
    let record = burn::store::ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
        .map_err(err)?;
    template.try_load_record(record).map_err(err)
}

/// Every tensor of a weights file is f32, as the networks' are. burn loads a record's tensors in
/// the file's own dtype and panics on a non-float one (found by `gdgr fuzz --target policy`: an
/// I32 tensor with the right name and shape, "Expected float dtype, got I32").
fn check_f32_tensors(bytes: &[u8], path: &Path) -> Result<()> {
    let err = |e: burn_pack::Error| LearnError::Checkpoint(format!("{}: {e}", path.display()));
    let reader = burn_pack::Reader::from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(err)?;
    for t in reader.into_tensors().map_err(err)? {
        let (name, dtype, ..) = t.into_parts().map_err(err)?;
        if dtype != burn::tensor::DType::F32 {
            return Err(LearnError::Checkpoint(format!(
                "{}: tensor {name} holds {dtype:?} values, the networks f32: not the weights \
                 of a gdgr policy (damaged?)",
                path.display()
            )));
        }
    }
    Ok(())
}

/// Writes JSON through a temporary file and a rename.
pub(crate) fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text =
        serde_json::to_string_pretty(value).map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    write_atomic(path, text.as_bytes())
}

/// Writes bytes through a temporary file and a rename.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(io_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io_err(path))
}

pub(crate) fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    serde_json::from_str(&text)
        .map_err(|e| LearnError::Checkpoint(format!("{}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped policy in a temporary folder, with `edit` applied to its policy.json.
    fn shipped_with(edit: impl FnOnce(&mut serde_json::Value)) -> tempfile::TempDir {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/four_rooms");
        let dir = tempfile::tempdir().unwrap();
        for f in ["actor.bpk", "critic.bpk"] {
            std::fs::copy(src.join(f), dir.path().join(f)).unwrap();
        }
        let mut json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(src.join("policy.json")).unwrap()).unwrap();
        edit(&mut json);
        std::fs::write(dir.path().join("policy.json"), json.to_string()).unwrap();
        dir
    }

    #[test]
    fn from_bytes_is_what_load_reads_and_refuses_weights_of_another_network() {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/four_rooms");
        let read = |n: &str| std::fs::read(src.join(n)).unwrap();
        let (a, ma) = Policy::load(&src).unwrap();
        let json = read("policy.json");
        let (b, mb) =
            Policy::from_bytes(&src, &json, read("actor.bpk"), read("critic.bpk")).unwrap();
        assert_eq!(ma, mb);
        let obs = [[-2.0f32, 1.5, 0.3, -0.2]];
        let goals = [[1.5f32, -2.5], [3.0, 3.0]];
        assert_eq!(a.act(&obs, &goals), b.act(&obs, &goals));
        assert_eq!(a.value(&obs, &goals), b.value(&obs, &goals));
        assert!(
            a.value(&obs, &goals).iter().all(|v| *v != 0.0),
            "loaded, not the zero template"
        );
        // The actor's weights where the critic's belong: refused naming the file (the zero
        // template never survives a load: every weight must be in the file).
        let e = Policy::from_bytes(&src, &json, read("actor.bpk"), read("actor.bpk"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("critic.bpk"), "{e}");
        let mut short = read("critic.bpk");
        short.truncate(short.len() / 2);
        let e = Policy::from_bytes(&src, &json, read("actor.bpk"), short)
            .unwrap_err()
            .to_string();
        assert!(e.contains("critic.bpk"), "{e}");
        let e = Policy::from_bytes(&src, b"{", read("actor.bpk"), read("critic.bpk"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("policy.json"), "{e}");
        // A missing file is named with the OS error.
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("policy.json"), &json).unwrap();
        let e = Policy::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("actor.bpk") && e.contains("No such file"), "{e}");
    }

    #[test]
    fn a_weights_file_of_integer_tensors_is_an_error_not_a_panic() {
        // Found by `gdgr fuzz --target policy` (case 8416546 of seed 1): a tensor of the right
        // name and shape typed I32 made burn panic while loading ("Expected float dtype").
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/four_rooms");
        let read = |n: &str| std::fs::read(src.join(n)).unwrap();
        let reader =
            burn_pack::Reader::from_bytes(burn::tensor::Bytes::from_bytes_vec(read("actor.bpk")))
                .unwrap();
        let tensors: Vec<burn_pack::Tensor> = reader
            .into_tensors()
            .unwrap()
            .into_iter()
            .enumerate()
            .map(|(i, t)| {
                let (name, dtype, shape, id, bytes) = t.into_parts().unwrap();
                let dtype = if i == 0 {
                    burn::tensor::DType::I32
                } else {
                    dtype
                };
                burn_pack::Tensor::new(name, dtype, shape, id, bytes)
            })
            .collect();
        let retyped = burn_pack::Writer::new(tensors)
            .into_bytes()
            .unwrap()
            .to_vec();
        let e = Policy::from_bytes(&src, &read("policy.json"), retyped, read("critic.bpk"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("actor.bpk") && e.contains("holds I32 values"),
            "{e}"
        );
    }

    #[test]
    fn a_config_a_config_file_could_not_have_is_an_error_not_a_panic() {
        // Found by `gdgr fuzz --target policy` (10M cases, 17 panics, e.g. case 640957):
        // "log_std_min": 20 with log_std_max 2 loaded, then panicked in f32::clamp on the first
        // action. The policy's config passes the checks of a config file.
        let dir = shipped_with(|j| j["config"]["log_std_min"] = serde_json::json!(20.0));
        let e = Policy::load(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("policy.json")
                && e.contains("log_std_min")
                && e.contains("below log_std_max"),
            "{e}"
        );
        let dir = shipped_with(|j| j["config"]["gamma"] = serde_json::json!(2.0));
        assert!(Policy::load(dir.path()).is_err());
    }

    #[test]
    fn a_huge_hidden_width_is_an_error_not_an_abort() {
        // Found by `gdgr fuzz --target policy`: `"actor_hidden": [1000000000, 128]` in the
        // shipped policy.json made Policy::load allocate 32 GB and abort the process.
        let dir = shipped_with(|j| {
            j["config"]["actor_hidden"] = serde_json::json!([1_000_000_000u64, 128])
        });
        let e = Policy::load(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("actor.bpk") && e.contains("hidden widths"),
            "{e}"
        );
        let dir = shipped_with(|j| j["config"]["critic_hidden"] = serde_json::json!([u64::MAX]));
        let e = Policy::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("critic.bpk"), "{e}");
        // The shipped policy itself still loads.
        let dir = shipped_with(|_| {});
        Policy::load(dir.path()).unwrap();
    }
}
