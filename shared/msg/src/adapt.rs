//! Goal adaptation, request-response on `gdgr/<prefix>/adapt`: a [`GrTask`] request, one
//! [`AdaptationReply`] (holding an [`AdaptationDecision`] per goal) as the response.
//!
//! One reply per task rather than a stream of per-goal responses: the recognizer needs every goal's
//! policy before it can start, and a single response is one validation and one wait.

use iceoryx2::prelude::*;

use gdgr_core::Maze;
use gdgr_core::consts::MAX_MAZE_SIDE;

use crate::check::Check;
use crate::codes::{DecisionKind, RefusalReason};
use crate::demo::AgentName;
use crate::error::ValidationError;
use crate::{GOAL_DIM, MAX_GOALS, Validate};

/// Options of a [`GrTask`]; all zero means "the worker's defaults".
///
/// Layout (16 bytes, align 4): `success_threshold` 0, `eval_episodes` 4, `fine_tune_steps` 8,
/// `flags` 12.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.GrTaskOptions.v1")]
pub struct GrTaskOptions {
    /// Success-rate threshold in (0, 1] a policy must reach; 0 = worker default.
    pub success_threshold: f32,
    /// Evaluation episodes per goal; 0 = worker default.
    pub eval_episodes: u32,
    /// Fine-tuning budget in environment steps per goal; 0 = worker default.
    pub fine_tune_steps: u32,
    /// Bit set of [`GrTaskOptions::NO_FINE_TUNE`] and [`GrTaskOptions::NO_CACHE`].
    pub flags: u32,
}

impl GrTaskOptions {
    /// Cache hits and zero-shot only; refuse goals that would need fine-tuning.
    pub const NO_FINE_TUNE: u32 = 1;
    /// Ignore cached policies and measure again.
    pub const NO_CACHE: u32 = 2;
    const KNOWN_FLAGS: u32 = Self::NO_FINE_TUNE | Self::NO_CACHE;
    /// Upper bound on `eval_episodes` a peer may ask for.
    pub const MAX_EVAL_EPISODES: u32 = 100_000;
}

/// Bytes of a task's map on the wire: one bit per cell of the largest map
/// ([`gdgr_core::consts::MAX_MAZE_SIDE`] squared).
pub const MAZE_BYTES: usize = MAX_MAZE_SIDE * MAX_MAZE_SIDE / 8;

/// A goal-recognition task for the adaptation worker, with its domain: the dynamics hash and,
/// optionally, the map itself (a worker that does not know the domain adapts to it from the map:
/// DomainAdaptationPhase).
///
/// Layout (488 bytes, align 8): `task_id` 0, `domain_hash` 8, `goals` 16..272, `n_goals` 272,
/// `options` 276..292, `maze_width` 292, `maze_height` 293, `reserved` 294..296, `maze_walls`
/// 296..424 (row-major, bit `i % 8` of byte `i / 8` set when cell `i = y * width + x` is a
/// wall), `maze_name` 424..488 (an agent-style name, zeros for none). Goals at `n_goals..`,
/// wall bits past `width * height` and the whole map when `maze_width` is 0 must be zero.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.GrTask.v2")]
pub struct GrTask {
    pub task_id: u64,
    /// The environment's dynamics hash (`gdgr_core::dynamics_hash`) of the task's domain.
    pub domain_hash: u64,
    /// Candidate goals in world coordinates `[x, y]`.
    pub goals: [[f32; GOAL_DIM]; MAX_GOALS],
    /// Number of valid entries in `goals`, 1..=MAX_GOALS.
    pub n_goals: u32,
    pub options: GrTaskOptions,
    /// The map's size in cells, 1..=MAX_MAZE_SIDE each; 0 and 0: no map (a domain the worker
    /// knows by its hash).
    pub maze_width: u8,
    pub maze_height: u8,
    pub reserved: [u8; 2],
    pub maze_walls: [u8; MAZE_BYTES],
    /// The map's name (informative: the domain's identity is its cells and dynamics).
    pub maze_name: AgentName,
}

impl Default for GrTask {
    fn default() -> Self {
        Self {
            task_id: 0,
            domain_hash: 0,
            goals: [[0.0; GOAL_DIM]; MAX_GOALS],
            n_goals: 0,
            options: GrTaskOptions::default(),
            maze_width: 0,
            maze_height: 0,
            reserved: [0; 2],
            maze_walls: [0; MAZE_BYTES],
            maze_name: AgentName::default(),
        }
    }
}

const TASK: Check = Check("GrTask");

impl GrTask {
    pub fn new(
        task_id: u64,
        domain_hash: u64,
        goals: &[[f32; GOAL_DIM]],
        options: GrTaskOptions,
    ) -> Result<Self, ValidationError> {
        TASK.count("n_goals", goals.len() as u64, 1, MAX_GOALS as u64)?;
        let mut task = Self {
            task_id,
            domain_hash,
            n_goals: goals.len() as u32,
            options,
            ..Self::default()
        };
        task.goals[..goals.len()].copy_from_slice(goals);
        task.validate()?;
        Ok(task)
    }

    /// The valid goals (call on a validated task; clamped to the capacity).
    pub fn goals(&self) -> &[[f32; GOAL_DIM]] {
        &self.goals[..(self.n_goals as usize).min(MAX_GOALS)]
    }

    /// The same task carrying its map (its name made a wire name: characters other than
    /// letters, digits, '-', '_' and '.' become '_').
    pub fn with_maze(mut self, maze: &Maze) -> Result<Self, ValidationError> {
        TASK.count("maze_width", maze.width() as u64, 1, MAX_MAZE_SIDE as u64)?;
        TASK.count("maze_height", maze.height() as u64, 1, MAX_MAZE_SIDE as u64)?;
        self.maze_width = maze.width() as u8;
        self.maze_height = maze.height() as u8;
        self.maze_walls = [0; MAZE_BYTES];
        for y in 0..maze.height() {
            for x in 0..maze.width() {
                if maze.is_wall(gdgr_core::Cell::new(x, y)) {
                    let i = y * maze.width() + x;
                    self.maze_walls[i / 8] |= 1 << (i % 8);
                }
            }
        }
        let name = AgentName::sanitize(maze.name());
        self.maze_name = if name.is_empty() {
            AgentName::default()
        } else {
            AgentName::new(&name)?
        };
        self.validate()?;
        Ok(self)
    }

    /// The task's map, if it carries one (call on a validated task).
    pub fn maze(&self) -> Option<Result<Maze, gdgr_core::CoreError>> {
        if self.maze_width == 0 {
            return None;
        }
        let (w, h) = (self.maze_width as usize, self.maze_height as usize);
        let mut text = String::with_capacity((w + 1) * h);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                text.push(if self.maze_walls[i / 8] >> (i % 8) & 1 == 1 {
                    '#'
                } else {
                    '.'
                });
            }
            text.push('\n');
        }
        let name = match self.maze_name.as_str() {
            Some(n) if self.maze_name.0[0] != 0 => n.to_string(),
            _ => format!("domain-{:016x}", self.domain_hash),
        };
        Some(Maze::parse(&name, &text))
    }
}

impl Validate for GrTask {
    fn validate(&self) -> Result<(), ValidationError> {
        TASK.count("n_goals", self.n_goals as u64, 1, MAX_GOALS as u64)?;
        let n = self.n_goals as usize;
        for (i, g) in self.goals[..n].iter().enumerate() {
            if !g.iter().all(|v| v.is_finite()) {
                return Err(TASK.err("goals", Some(i), crate::error::Problem::NotFinite));
            }
        }
        // the one rule for a task's goals (gdgr_core::check_task_goals): each once
        if let Some((first, second)) = gdgr_core::first_duplicate(&self.goals[..n]) {
            return Err(TASK.err(
                "goals",
                Some(second),
                crate::error::Problem::Duplicate { first },
            ));
        }
        TASK.zero_tail("goals", &self.goals[n..], n)?;
        let o = &self.options;
        if o.success_threshold != 0.0 {
            TASK.range(
                "options.success_threshold",
                None,
                o.success_threshold,
                f32::MIN_POSITIVE,
                1.0,
            )?;
        }
        TASK.count(
            "options.eval_episodes",
            o.eval_episodes as u64,
            0,
            GrTaskOptions::MAX_EVAL_EPISODES as u64,
        )?;
        TASK.bits(
            "options.flags",
            o.flags as u64,
            GrTaskOptions::KNOWN_FLAGS as u64,
        )?;
        TASK.zero_bytes("reserved", &self.reserved)?;
        let (w, h) = (self.maze_width as usize, self.maze_height as usize);
        if w == 0 {
            TASK.equal("maze_height", 0, h as u64)?;
            TASK.zero_bytes("maze_walls", &self.maze_walls)?;
            return TASK.zero_bytes("maze_name", &self.maze_name.0);
        }
        TASK.count("maze_width", w as u64, 1, MAX_MAZE_SIDE as u64)?;
        TASK.count("maze_height", h as u64, 1, MAX_MAZE_SIDE as u64)?;
        let cells = w * h;
        for i in cells..MAZE_BYTES * 8 {
            if self.maze_walls[i / 8] >> (i % 8) & 1 == 1 {
                return Err(TASK.err("maze_walls", Some(i / 8), crate::error::Problem::NotZero));
            }
        }
        let walls: u32 = self.maze_walls.iter().map(|b| b.count_ones()).sum();
        if walls as usize >= cells {
            // a map without a free cell is no domain
            return Err(TASK.err(
                "maze_walls",
                None,
                crate::error::Problem::Mismatch {
                    expected: cells as u64 - 1,
                    found: walls as u64,
                },
            ));
        }
        self.maze_name.check(TASK, "maze_name")
    }
}

/// What the worker decided for one goal.
///
/// Layout (40 bytes, align 8): `elapsed_micros` 0, `goal_index` 8, `episodes` 12,
/// `success_rate` 16, `mean_steps` 20, `kind` 24, `refusal` 25, `reserved` 26..32,
/// `policy_id` 32.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.AdaptationDecision.v2")]
pub struct AdaptationDecision {
    /// Wall time the worker spent on this goal.
    pub elapsed_micros: u64,
    /// Index into [`GrTask::goals`].
    pub goal_index: u32,
    /// Evaluation episodes behind `success_rate` and `mean_steps` (0 if none were run).
    pub episodes: u32,
    /// Measured success rate in [0, 1] (0 if no episodes).
    pub success_rate: f32,
    /// Mean episode length in steps over the evaluation episodes (0 if none).
    pub mean_steps: f32,
    /// A [`DecisionKind`] code.
    pub kind: u8,
    /// A [`RefusalReason`] code when `kind` is `Refused`, else
    /// [`NO_REFUSAL_CODE`](crate::NO_REFUSAL_CODE).
    pub refusal: u8,
    pub reserved: [u8; 6],
    /// Which policy serves this goal: 0 is the GC policy itself (cache hit or zero-shot), any
    /// other value names a fine-tuned goal policy held by the store owner.
    pub policy_id: u64,
}

const DECISION: Check = Check("AdaptationDecision");

impl AdaptationDecision {
    pub fn new(
        goal_index: u32,
        kind: DecisionKind,
        refusal: Option<RefusalReason>,
        success_rate: f32,
        episodes: u32,
        mean_steps: f32,
        elapsed_micros: u64,
    ) -> Result<Self, ValidationError> {
        let d = Self {
            elapsed_micros,
            goal_index,
            episodes,
            success_rate,
            mean_steps,
            kind: kind.code(),
            refusal: RefusalReason::to_wire(refusal),
            reserved: [0; 6],
            policy_id: 0,
        };
        d.validate()?;
        Ok(d)
    }

    /// This decision served by the fine-tuned goal policy `policy_id` (0 = the GC policy).
    pub fn with_policy_id(mut self, policy_id: u64) -> Self {
        self.policy_id = policy_id;
        self
    }

    /// The decision kind (call on a validated decision).
    pub fn kind(&self) -> Result<DecisionKind, ValidationError> {
        DECISION.code("kind", self.kind)
    }

    /// Why the goal was refused, `None` for a decision that is not a refusal (call on a
    /// validated decision).
    pub fn refusal(&self) -> Result<Option<RefusalReason>, ValidationError> {
        DECISION.refusal(self.refusal)
    }

    fn validate_as(&self, check: Check, index: Option<usize>) -> Result<(), ValidationError> {
        let with_index = |e: ValidationError| ValidationError {
            index: index.or(e.index),
            ..e
        };
        let kind: DecisionKind = check.code("kind", self.kind).map_err(with_index)?;
        let refusal = check.refusal(self.refusal).map_err(with_index)?;
        if (kind == DecisionKind::Refused) != refusal.is_some() {
            return Err(with_index(check.err(
                "refusal",
                None,
                crate::error::Problem::UnknownCode {
                    value: self.refusal as u64,
                },
            )));
        }
        check
            .count(
                "goal_index",
                self.goal_index as u64,
                0,
                MAX_GOALS as u64 - 1,
            )
            .map_err(with_index)?;
        check.range("success_rate", index, self.success_rate, 0.0, 1.0)?;
        check.range("mean_steps", index, self.mean_steps, 0.0, f32::MAX)?;
        check
            .zero_bytes("reserved", &self.reserved)
            .map_err(with_index)
    }
}

impl Validate for AdaptationDecision {
    fn validate(&self) -> Result<(), ValidationError> {
        self.validate_as(DECISION, None)
    }
}

/// DomainAdaptationPhase's decision for the task's domain, in an [`AdaptationReply`].
///
/// Layout (40 bytes, align 8): `elapsed_micros` 0, `train_updates` 8, `budget_updates` 16,
/// `success_rate` 24, `best_zero_shot` 28, `eval_episodes` 32, `decision` 36, `cache_hit` 37,
/// `pending` 38, `trainer` 39.
///
/// `pending` 1: the domain's policy is being trained (`decision` says transfer or from scratch,
/// `train_updates` of `budget_updates` are done, `success_rate` is the training's latest); the
/// reply's goal decisions are placeholders (refused, internal) and the client asks again with
/// the same task until a reply is not pending.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.DomainReport.v2")]
pub struct DomainReport {
    /// Wall time of the decision in this request (0 for a cache hit of a known domain); while
    /// pending, since the domain's adaptation started.
    pub elapsed_micros: u64,
    /// Gradient updates spent training for the domain when it was decided (done so far while
    /// pending).
    pub train_updates: u64,
    /// The training's budget of updates (0 when nothing was trained).
    pub budget_updates: u64,
    /// The serving policy's measured success on the domain, in [0, 1] (while pending, the
    /// training's latest).
    pub success_rate: f32,
    /// The best stored policy's measured zero-shot success when the domain was decided (0
    /// when none was measured).
    pub best_zero_shot: f32,
    /// Evaluation episodes run in this request for the domain.
    pub eval_episodes: u32,
    /// [`DomainReport::NONE`] (no decision: a refused domain, or one decided before decisions
    /// were recorded), `IMPORTED`, `ZERO_SHOT`, `TRANSFER` or `FROM_SCRATCH`.
    pub decision: u8,
    /// 1: the domain was known (its stored policy, nothing measured now); 0: decided now.
    pub cache_hit: u8,
    /// 1: the domain's policy is not ready yet (see the type's docs); 0: ready.
    pub pending: u8,
    /// Where the domain's policy is (or was) trained: [`DomainReport::TRAINER_NONE`],
    /// `TRAINER_LEARNER` or `TRAINER_ADAPTER`.
    pub trainer: u8,
}

impl DomainReport {
    pub const NONE: u8 = 0;
    pub const IMPORTED: u8 = 1;
    pub const ZERO_SHOT: u8 = 2;
    pub const TRANSFER: u8 = 3;
    pub const FROM_SCRATCH: u8 = 4;
    pub const TRAINER_NONE: u8 = 0;
    pub const TRAINER_LEARNER: u8 = 1;
    pub const TRAINER_ADAPTER: u8 = 2;
    pub const TRAINERS: [&'static str; 3] = ["-", "learner", "adapter"];
    /// The decision codes' names, by code.
    pub const NAMES: [&'static str; 5] =
        ["none", "imported", "zero_shot", "transfer", "from_scratch"];

    /// The decision's name (call on a validated report).
    pub fn decision_name(&self) -> &'static str {
        Self::NAMES
            .get(self.decision as usize)
            .copied()
            .unwrap_or("?")
    }

    fn validate_in(&self, c: Check) -> Result<(), ValidationError> {
        c.count(
            "domain.decision",
            self.decision as u64,
            0,
            Self::NAMES.len() as u64 - 1,
        )?;
        c.flag("domain.cache_hit", None, self.cache_hit)?;
        c.flag("domain.pending", None, self.pending)?;
        c.count(
            "domain.trainer",
            self.trainer as u64,
            0,
            Self::TRAINERS.len() as u64 - 1,
        )?;
        c.range("domain.success_rate", None, self.success_rate, 0.0, 1.0)?;
        c.range("domain.best_zero_shot", None, self.best_zero_shot, 0.0, 1.0)
    }

    /// The domain's policy is still being trained: ask again.
    pub fn is_pending(&self) -> bool {
        self.pending == 1
    }

    pub fn trainer_name(&self) -> &'static str {
        Self::TRAINERS
            .get(self.trainer as usize)
            .copied()
            .unwrap_or("?")
    }
}

/// The adaptation worker's answer to a [`GrTask`]: one decision per goal, in goal order, and
/// the domain's.
///
/// Layout (1336 bytes, align 8): `task_id` 0, `n_goals` 8, `reserved` 12, `decisions`
/// 16..1296 (40 bytes each), `domain` 1296..1336. `decisions[i].goal_index == i`; entries at
/// `n_goals..` are zero.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.AdaptationReply.v4")]
pub struct AdaptationReply {
    pub task_id: u64,
    pub n_goals: u32,
    pub reserved: u32,
    pub decisions: [AdaptationDecision; MAX_GOALS],
    pub domain: DomainReport,
}

const REPLY: Check = Check("AdaptationReply");

impl AdaptationReply {
    /// A validated reply; `decisions[i]` must be about goal `i`.
    pub fn new(task_id: u64, decisions: &[AdaptationDecision]) -> Result<Self, ValidationError> {
        REPLY.count("n_goals", decisions.len() as u64, 1, MAX_GOALS as u64)?;
        let mut r = Self {
            task_id,
            n_goals: decisions.len() as u32,
            ..Self::default()
        };
        r.decisions[..decisions.len()].copy_from_slice(decisions);
        r.validate()?;
        Ok(r)
    }

    pub fn decisions(&self) -> &[AdaptationDecision] {
        &self.decisions[..(self.n_goals as usize).min(MAX_GOALS)]
    }

    /// The same reply with the domain's decision.
    pub fn with_domain(mut self, domain: DomainReport) -> Result<Self, ValidationError> {
        self.domain = domain;
        self.validate()?;
        Ok(self)
    }
}

impl Validate for AdaptationReply {
    fn validate(&self) -> Result<(), ValidationError> {
        REPLY.count("n_goals", self.n_goals as u64, 1, MAX_GOALS as u64)?;
        REPLY.equal("reserved", 0, self.reserved as u64)?;
        let n = self.n_goals as usize;
        for (i, d) in self.decisions[..n].iter().enumerate() {
            let d_check = Check("AdaptationReply.decisions");
            d.validate_as(d_check, Some(i))?;
            if d.goal_index as usize != i {
                return Err(ValidationError {
                    index: Some(i),
                    ..d_check
                        .equal("goal_index", i as u64, d.goal_index as u64)
                        .unwrap_err()
                });
            }
        }
        REPLY.zero_tail("decisions", &self.decisions[n..], n)?;
        self.domain.validate_in(REPLY)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decision(i: u32) -> AdaptationDecision {
        AdaptationDecision::new(i, DecisionKind::ZeroShot, None, 0.9, 20, 150.5, 1234).unwrap()
    }

    #[test]
    fn a_task_carries_its_map_bit_for_bit() {
        let maze = gdgr_core::Maze::parse(
            "two corridors",
            "#########\n#.......#\n#.#####.#\n#.......#\n#########\n",
        )
        .unwrap();
        let hash = gdgr_core::dynamics_hash(&maze, &gdgr_core::EnvConfig::default());
        let t = GrTask::new(1, hash, &[[1.0, 2.0]], GrTaskOptions::default())
            .unwrap()
            .with_maze(&maze)
            .unwrap();
        let back = t.maze().unwrap().unwrap();
        assert_eq!(back.to_ascii(), maze.to_ascii());
        assert_eq!(back.name(), "two_corridors");
        assert_eq!(
            gdgr_core::dynamics_hash(&back, &gdgr_core::EnvConfig::default()),
            hash
        );
        assert!(
            GrTask::new(1, hash, &[[1.0, 2.0]], GrTaskOptions::default())
                .unwrap()
                .maze()
                .is_none()
        );
        // a wall bit past the map, a map without a free cell, a height without a width
        let mut bad = t;
        bad.maze_walls[MAZE_BYTES - 1] = 0x80;
        assert_eq!(bad.validate().unwrap_err().field, "maze_walls");
        let mut bad = t;
        bad.maze_walls[..6].fill(0xff);
        assert_eq!(bad.validate().unwrap_err().field, "maze_walls");
        let mut bad = t;
        bad.maze_width = 0;
        assert_eq!(bad.validate().unwrap_err().field, "maze_height");
        let mut bad = t;
        bad.maze_width = 33;
        assert_eq!(bad.validate().unwrap_err().field, "maze_width");
    }

    #[test]
    fn a_reply_carries_the_domain_decision() {
        let r = AdaptationReply::new(3, &[decision(0)]).unwrap();
        assert_eq!(r.domain.decision_name(), "none");
        let d = DomainReport {
            decision: DomainReport::TRANSFER,
            success_rate: 0.95,
            best_zero_shot: 0.3,
            train_updates: 2000,
            ..DomainReport::default()
        };
        let r = r.with_domain(d).unwrap();
        assert_eq!(r.domain.decision_name(), "transfer");
        let bad = DomainReport { decision: 9, ..d };
        assert_eq!(r.with_domain(bad).unwrap_err().field, "domain.decision");
        let bad = DomainReport {
            best_zero_shot: 1.5,
            ..d
        };
        assert_eq!(
            r.with_domain(bad).unwrap_err().field,
            "domain.best_zero_shot"
        );
    }

    #[test]
    fn task_validation() {
        let t = GrTask::new(1, 42, &[[1.0, 2.0], [3.0, 4.0]], GrTaskOptions::default()).unwrap();
        assert_eq!(t.goals(), &[[1.0, 2.0], [3.0, 4.0]]);
        let e = GrTask::new(1, 42, &[], GrTaskOptions::default()).unwrap_err();
        assert_eq!((e.message, e.field), ("GrTask", "n_goals"));
        let e =
            GrTask::new(1, 42, &[[0.0; 2]; MAX_GOALS + 1], GrTaskOptions::default()).unwrap_err();
        assert_eq!(e.field, "n_goals");
        let e = GrTask::new(1, 42, &[[0.0, f32::NAN]], GrTaskOptions::default()).unwrap_err();
        assert_eq!((e.field, e.index), ("goals", Some(0)));
        let opts = GrTaskOptions {
            success_threshold: 1.5,
            ..Default::default()
        };
        assert_eq!(
            GrTask::new(1, 42, &[[0.0; 2]], opts).unwrap_err().field,
            "options.success_threshold"
        );
        let opts = GrTaskOptions {
            flags: 8,
            ..Default::default()
        };
        assert_eq!(
            GrTask::new(1, 42, &[[0.0; 2]], opts).unwrap_err().field,
            "options.flags"
        );
        let mut t = t;
        t.n_goals = 1; // goal 1 is non-zero past the count
        assert_eq!(t.validate().unwrap_err().index, Some(1));
        t.n_goals = 33;
        assert_eq!(t.validate().unwrap_err().field, "n_goals");
    }

    /// The one rule of a task's goals (gdgr_core::first_duplicate: within SAME_GOAL_DISTANCE)
    /// on the wire: a goal listed twice is refused naming both entries; one goal is a task.
    #[test]
    fn adaptation_task_goals_are_distinct() {
        let dup = [[1.0, 2.0], [-1.0, 0.5], [1.0, 2.0]];
        let e = GrTask::new(7, 9, &dup, GrTaskOptions::default()).unwrap_err();
        assert_eq!(
            (e.field, e.index, e.problem.clone()),
            (
                "goals",
                Some(2),
                crate::error::Problem::Duplicate { first: 0 }
            )
        );
        assert_eq!(e.to_string(), "GrTask.goals[2]: repeats entry 0");
        // nearer than SAME_GOAL_DISTANCE is the same goal, as everywhere else
        let near = [
            [1.0, 2.0],
            [1.0 + gdgr_core::consts::SAME_GOAL_DISTANCE / 2.0, 2.0],
        ];
        let e = GrTask::new(7, 9, &near, GrTaskOptions::default()).unwrap_err();
        assert_eq!(
            (e.index, e.problem),
            (Some(1), crate::error::Problem::Duplicate { first: 0 })
        );
        GrTask::new(7, 9, &dup[..1], GrTaskOptions::default()).unwrap();
        // raw bytes as the receiver sees them: validate() refuses the copy too
        let mut t = GrTask::new(7, 9, &dup[..2], GrTaskOptions::default()).unwrap();
        t.n_goals = 3;
        t.goals[2] = t.goals[1];
        assert_eq!(
            t.validate().unwrap_err().problem,
            crate::error::Problem::Duplicate { first: 1 }
        );
    }

    #[test]
    fn decision_validation() {
        decision(0).validate().unwrap();
        let r = AdaptationDecision::new(
            3,
            DecisionKind::Refused,
            Some(RefusalReason::InWall),
            0.0,
            0,
            0.0,
            5,
        )
        .unwrap();
        assert_eq!(r.kind(), Ok(DecisionKind::Refused));
        assert_eq!(r.refusal(), Ok(Some(RefusalReason::InWall)));
        assert_eq!(decision(0).refusal(), Ok(None));
        let e =
            AdaptationDecision::new(3, DecisionKind::Refused, None, 0.0, 0, 0.0, 5).unwrap_err();
        assert_eq!(e.field, "refusal");
        let e = AdaptationDecision::new(
            3,
            DecisionKind::FineTuned,
            Some(RefusalReason::Internal),
            0.5,
            1,
            1.0,
            5,
        )
        .unwrap_err();
        assert_eq!(e.field, "refusal");
        let e =
            AdaptationDecision::new(3, DecisionKind::CacheHit, None, 1.01, 1, 1.0, 5).unwrap_err();
        assert_eq!(e.field, "success_rate");
        let mut d = decision(0);
        d.kind = 0;
        assert_eq!(d.validate().unwrap_err().field, "kind");
    }

    #[test]
    fn reply_validation() {
        let r = AdaptationReply::new(9, &[decision(0), decision(1)]).unwrap();
        assert_eq!(r.decisions().len(), 2);
        let e = AdaptationReply::new(9, &[decision(0), decision(0)]).unwrap_err();
        assert_eq!(
            (e.message, e.field, e.index),
            ("AdaptationReply.decisions", "goal_index", Some(1))
        );
        let mut bad = r;
        bad.decisions[1].mean_steps = f32::NAN;
        let e = bad.validate().unwrap_err();
        assert_eq!((e.field, e.index), ("mean_steps", Some(1)));
        let mut bad = r;
        bad.n_goals = 40;
        assert_eq!(bad.validate().unwrap_err().field, "n_goals");
    }
}
