//! The goal policies a task is scored with: the GC policy (policy id 0) conditioned on each goal,
//! or a goal's fine-tuned copy (any other id), loaded once per id from the folders the store
//! owner exports, and combined per task into one [`GoalModel`].

use std::cell::RefCell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use gdgr_core::{EnvConfig, GoalMode, Maze};
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::model::{GoalModel, ModelError, check_len};
use gdgr_recognize::observer::ObserverState;

/// The policy id of the goal-conditioned policy.
pub const GC_POLICY_ID: u64 = 0;

/// Why a policy could not be provided.
#[derive(Debug, thiserror::Error)]
pub enum ModelsError {
    #[error("policy {id}: no policy folder at {}", dir.display())]
    Missing { id: u64, dir: PathBuf },
    #[error("policy {id} in {}: {reason}", dir.display())]
    Load {
        id: u64,
        dir: PathBuf,
        reason: String,
    },
    #[error("observed agent {agent:?} ({}): {reason}", path.display())]
    Observer {
        agent: String,
        path: PathBuf,
        reason: String,
    },
}

/// Where policies come from and the ones loaded so far.
///
/// The primary domain is the GC policy's of [`Models::open`]; a task of another domain is
/// scored with that domain's GC policy and map, exported by the store owner to
/// `gdgr_store::domain_export_dir` and loaded on the domain's first task ([`Models::domain`]).
pub struct Models {
    state: PathBuf,
    gc_dir: PathBuf,
    maze: Maze,
    domain_hash: u64,
    gamma_steps: (f32, f32),
    loaded: RefCell<HashMap<u64, Rc<PolicyGoalModel>>>,
    /// Other domains' maps and GC policies, by dynamics hash.
    domains: RefCell<HashMap<u64, (Maze, Rc<PolicyGoalModel>)>>,
}

/// The GC policy of a policy folder with its maze, checked against each other (the primary
/// policy and every exported domain's load through here).
fn load_gc_policy(dir: &Path) -> Result<(Policy, gdgr_learn::PolicyMeta, Maze), ModelsError> {
    if !dir.join("policy.json").is_file() {
        return Err(ModelsError::Missing {
            id: GC_POLICY_ID,
            dir: dir.to_path_buf(),
        });
    }
    let load_err = |reason: String| ModelsError::Load {
        id: GC_POLICY_ID,
        dir: dir.to_path_buf(),
        reason,
    };
    let (policy, meta) = Policy::load(dir).map_err(|e| load_err(e.to_string()))?;
    let maze =
        Maze::parse(&meta.map, &meta.maze_ascii).map_err(|e| load_err(format!("its maze: {e}")))?;
    let env = EnvConfig {
        goal: GoalMode::Random,
        ..meta.env.clone()
    };
    meta.check_matches(&maze, &env)
        .map_err(|e| load_err(e.to_string()))?;
    Ok((policy, meta, maze))
}

impl Models {
    /// Loads the GC policy: from `gdgr_store::export_dir(state, 0)` when that folder exists, else
    /// from `fallback_gc` (the shipped policy). Its maze and dynamics hash define the domain.
    pub fn open(state: &Path, fallback_gc: &Path) -> Result<Self, ModelsError> {
        let exported = gdgr_store::export_dir(state, GC_POLICY_ID);
        let gc_dir = if exported.join("policy.json").is_file() {
            exported
        } else {
            fallback_gc.to_path_buf()
        };
        let (policy, meta, maze) = load_gc_policy(&gc_dir)?;
        let load_err = |reason: String| ModelsError::Load {
            id: GC_POLICY_ID,
            dir: gc_dir.clone(),
            reason,
        };
        let domain_hash = u64::from_str_radix(&meta.dynamics_hash, 16)
            .map_err(|e| load_err(format!("dynamics hash {:?}: {e}", meta.dynamics_hash)))?;
        let gc = Rc::new(PolicyGoalModel::new(policy, &meta, maze.clone()));
        tracing::info!(dir = %gc_dir.display(), map = %meta.map, domain = %meta.dynamics_hash, updates = meta.updates, "GC policy loaded");
        Ok(Self {
            state: state.to_path_buf(),
            gc_dir,
            maze,
            domain_hash,
            gamma_steps: (meta.config.gamma, meta.env.max_episode_steps as f32),
            loaded: RefCell::new(HashMap::from([(GC_POLICY_ID, gc)])),
            domains: RefCell::new(HashMap::new()),
        })
    }

    /// The map and GC policy of domain `hash`: the primary domain's, or the domain folder the
    /// store owner exported (loaded once; its policy must name the domain). A domain never
    /// exported is [`ModelsError::Missing`].
    pub fn domain(&self, hash: u64) -> Result<(Maze, Rc<PolicyGoalModel>), ModelsError> {
        if hash == self.domain_hash {
            return Ok((self.maze.clone(), self.get(GC_POLICY_ID)?));
        }
        if let Some((m, gc)) = self.domains.borrow().get(&hash) {
            return Ok((m.clone(), gc.clone()));
        }
        let dir = gdgr_store::domain_export_dir(&self.state, gdgr_store::DomainId(hash));
        let (policy, meta, maze) = load_gc_policy(&dir)?;
        if meta.dynamics_hash != format!("{hash:016x}") {
            return Err(ModelsError::Load {
                id: GC_POLICY_ID,
                dir,
                reason: format!(
                    "the folder of domain {hash:016x} holds a policy of domain {}",
                    meta.dynamics_hash
                ),
            });
        }
        let gc = Rc::new(PolicyGoalModel::new(policy, &meta, maze.clone()));
        tracing::info!(dir = %dir.display(), map = %meta.map, domain = %meta.dynamics_hash, "GC policy of another domain loaded");
        self.domains
            .borrow_mut()
            .insert(hash, (maze.clone(), gc.clone()));
        Ok((maze, gc))
    }

    pub fn maze(&self) -> &Maze {
        &self.maze
    }

    /// The dynamics hash of the domain the policies were trained for.
    pub fn domain_hash(&self) -> u64 {
        self.domain_hash
    }

    pub fn gc_dir(&self) -> &Path {
        &self.gc_dir
    }

    /// What the store owner last exported of observed agent `agent` (an empty state when it
    /// exported nothing: the agent was never learned). A bad export is an error naming its file.
    pub fn observer(&self, agent: &str) -> Result<ObserverState, ModelsError> {
        let bad = |reason: String| ModelsError::Observer {
            agent: agent.to_string(),
            path: gdgr_store::observer_export_path(&self.state, agent),
            reason,
        };
        match gdgr_store::ObserverRecord::read_export(&self.state, agent) {
            Ok(None) => Ok(ObserverState::default()),
            Ok(Some(r)) => {
                ObserverState::from_stats(r.stats_format, &r.stats, r.demos, r.model_weights)
                    .map_err(bad)
            }
            Err(e) => Err(bad(e.to_string())),
        }
    }

    /// The folder of policy `id`.
    pub fn dir_of(&self, id: u64) -> PathBuf {
        if id == GC_POLICY_ID {
            self.gc_dir.clone()
        } else {
            gdgr_store::export_dir(&self.state, id)
        }
    }

    /// Policy `id`, loaded on first use and checked to be of the primary domain.
    pub fn get(&self, id: u64) -> Result<Rc<PolicyGoalModel>, ModelsError> {
        self.get_in(id, &self.maze)
    }

    /// Goal policy `id` (not 0), loaded on first use and checked to be of `maze`'s domain.
    fn get_in(&self, id: u64, maze: &Maze) -> Result<Rc<PolicyGoalModel>, ModelsError> {
        if let Some(m) = self.loaded.borrow().get(&id) {
            return Ok(m.clone());
        }
        let dir = self.dir_of(id);
        if !dir.join("policy.json").is_file() {
            return Err(ModelsError::Missing { id, dir });
        }
        let load_err = |reason: String| ModelsError::Load {
            id,
            dir: dir.clone(),
            reason,
        };
        let (policy, meta) = Policy::load(&dir).map_err(|e| load_err(e.to_string()))?;
        let env = EnvConfig {
            goal: GoalMode::Random,
            ..meta.env.clone()
        };
        meta.check_matches(maze, &env)
            .map_err(|e| load_err(e.to_string()))?;
        if (meta.config.gamma, meta.env.max_episode_steps as f32) != self.gamma_steps {
            tracing::warn!(
                id,
                "goal policy has another discount or step limit than the GC policy: its values are converted with its own"
            );
        }
        let m = Rc::new(PolicyGoalModel::new(policy, &meta, maze.clone()));
        tracing::info!(id, dir = %dir.display(), "goal policy loaded");
        self.loaded.borrow_mut().insert(id, m.clone());
        Ok(m)
    }

    /// The model of one task: `policy_ids[i]` scores goal `i`; any further point it is asked
    /// about (the marginal scorer's intermediate targets, queried after the goals) is scored by
    /// the GC policy.
    pub fn task_model(&self, policy_ids: &[u64]) -> Result<TaskModel, ModelsError> {
        self.task_model_in(self.domain_hash, policy_ids)
    }

    /// [`Models::task_model`] in domain `hash` ([`Models::domain`]): policy id 0 is that
    /// domain's GC policy, the others its goal policies.
    pub fn task_model_in(&self, hash: u64, policy_ids: &[u64]) -> Result<TaskModel, ModelsError> {
        let (maze, gc) = self.domain(hash)?;
        let mut parts: Vec<(u64, Rc<PolicyGoalModel>, Vec<usize>)> = Vec::new();
        for (i, &id) in policy_ids.iter().enumerate() {
            match parts.iter_mut().find(|p| p.0 == id) {
                Some(p) => p.2.push(i),
                None => {
                    let m = if id == GC_POLICY_ID {
                        gc.clone()
                    } else {
                        self.get_in(id, &maze)?
                    };
                    parts.push((id, m, vec![i]))
                }
            }
        }
        let name = match parts.as_slice() {
            [(GC_POLICY_ID, ..)] => gdgr_learn::GC_POLICY_MODEL,
            [_] => "goal-policy",
            _ => "gc-policy+goal-policies",
        };
        Ok(TaskModel {
            name,
            gc_part: parts.iter().position(|p| p.0 == GC_POLICY_ID),
            gc,
            parts: parts.into_iter().map(|(_, m, idx)| (m, idx)).collect(),
            n_goals: policy_ids.len(),
            maze,
        })
    }
}

/// The goal models of one task as one [`GoalModel`]: goals sharing a policy are scored in one
/// batched forward pass (a task on the GC policy alone: one pass for all its goals and the
/// points queried after them).
pub struct TaskModel {
    name: &'static str,
    parts: Vec<(Rc<PolicyGoalModel>, Vec<usize>)>,
    /// Which of `parts` is the GC policy's, if any goal uses it.
    gc_part: Option<usize>,
    /// The GC policy: it scores every queried point after the task's goals.
    gc: Rc<PolicyGoalModel>,
    n_goals: usize,
    maze: Maze,
}

impl TaskModel {
    /// Forward passes per query of the task's goals (the number of distinct policies of the
    /// task).
    pub fn passes(&self) -> usize {
        self.parts.len()
    }

    /// Calls `f` once per policy with the points it scores among `goals` (the task's goals, then
    /// any further points) and scatters its `k` outputs per point into `out`.
    fn each<T: Copy + Default>(
        &self,
        what: &'static str,
        goals: &[[f32; 2]],
        k: usize,
        out: &mut [T],
        f: impl Fn(&PolicyGoalModel, &[[f32; 2]], &mut [T]) -> Result<(), ModelError>,
    ) -> Result<(), ModelError> {
        check_len(what, goals.len() * k, out.len())?;
        if goals.len() < self.n_goals {
            return Err(ModelError::OutputLength {
                what,
                goals: self.n_goals,
                got: goals.len(),
            });
        }
        let extra = self.n_goals..goals.len();
        // One policy for everything: one pass over all points.
        if let [_] = self.parts.as_slice()
            && (extra.is_empty() || self.gc_part == Some(0))
        {
            return f(&self.parts[0].0, goals, out);
        }
        let mut passes: Vec<(&PolicyGoalModel, Vec<usize>)> = self
            .parts
            .iter()
            .map(|(m, idx)| (m.as_ref(), idx.clone()))
            .collect();
        if !extra.is_empty() {
            match self.gc_part {
                Some(i) => passes[i].1.extend(extra),
                None => passes.push((self.gc.as_ref(), extra.collect())),
            }
        }
        for (m, idx) in passes {
            let sub: Vec<[f32; 2]> = idx.iter().map(|&i| goals[i]).collect();
            let mut tmp = vec![T::default(); idx.len() * k];
            f(m, &sub, &mut tmp)?;
            for (j, &i) in idx.iter().enumerate() {
                out[i * k..(i + 1) * k].copy_from_slice(&tmp[j * k..(j + 1) * k]);
            }
        }
        Ok(())
    }
}

impl GoalModel for TaskModel {
    fn action_log_likelihood(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        self.each("action log-likelihood", goals, 1, out, |m, g, o| {
            m.action_log_likelihood(obs, action, g, o)
        })
    }

    fn action_log_likelihood_scaled(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        scales: &[f32],
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        self.each(
            "scaled action log-likelihood",
            goals,
            scales.len(),
            out,
            |m, g, o| m.action_log_likelihood_scaled(obs, action, g, scales, o),
        )
    }

    fn value(&self, obs: [f32; 4], goals: &[[f32; 2]], out: &mut [f32]) -> Result<(), ModelError> {
        self.each("value", goals, 1, out, |m, g, o| m.value(obs, g, o))
    }

    fn mean_action(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        self.each("mean action", goals, 1, out, |m, g, o| {
            m.mean_action(obs, g, o)
        })
    }

    fn action_spread(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        self.each("action spread", goals, 1, out, |m, g, o| {
            m.action_spread(obs, g, o)
        })
    }

    fn name(&self) -> &str {
        self.name
    }

    fn maze(&self) -> Option<&Maze> {
        Some(&self.maze)
    }
}
