//! The task sequence file (`config/tasks/four_rooms.toml`), embedded as the default.

use std::path::Path;

use anyhow::Context;
use serde::{Deserialize, Serialize};

/// The shipped task sequence, identical to `config/tasks/four_rooms.toml` (a test checks).
pub const DEFAULT_TASKS_TOML: &str = include_str!("../../../config/tasks/four_rooms.toml");
/// Where the shipped task sequence lives, relative to the repository root.
pub const DEFAULT_TASKS_FILE: &str = "config/tasks/four_rooms.toml";
/// Most random tasks a sequence may draw (`random.count`): more would plan for hours, and a
/// count near `usize::MAX` never ends.
pub const MAX_RANDOM_TASKS: usize = 100_000;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSequence {
    #[serde(default = "default_map")]
    pub map: String,
    #[serde(default = "default_seed")]
    pub seed: u64,
    #[serde(default)]
    pub agent: AgentConfig,
    #[serde(default, rename = "task")]
    pub tasks: Vec<TaskSpec>,
    #[serde(default)]
    pub random: RandomTasks,
    #[serde(default)]
    pub timeouts: Timeouts,
}

fn default_map() -> String {
    "four_rooms".into()
}
fn default_seed() -> u64 {
    7
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentKindName {
    Expert,
    GcPolicy,
    Waypoint,
    Detour,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AgentConfig {
    /// The observed agent's name: the recognizer scores with the observer model the store
    /// learned of it and hands it the trace to learn from. Default `default`.
    pub name: String,
    pub kind: AgentKindName,
    pub noise: f32,
    pub max_steps: u32,
    pub rate_hz: f32,
    pub observe_every: u32,
    pub with_actions: bool,
}

impl AgentConfig {
    /// The agent's name in task `index` (0-based): `name` with `{task}` replaced by the task's
    /// number (1-based). A name without `{task}` is one recurring agent, learned along the
    /// sequence; with it every task observes a new agent (the control of a learning curve).
    pub fn name_for_task(&self, index: usize) -> String {
        self.name.replacen("{task}", &(index + 1).to_string(), 1)
    }
}

impl Default for AgentConfig {
    fn default() -> Self {
        Self {
            name: gdgr_core::consts::DEFAULT_AGENT.to_string(),
            kind: AgentKindName::Expert,
            noise: 0.1,
            max_steps: 1000,
            rate_hz: 500.0,
            observe_every: 1,
            with_actions: true,
        }
    }
}

/// One listed task: cells in the gr_envs (x, y) convention.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    pub name: String,
    pub start: String,
    pub goals: String,
    pub true_goal: usize,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomTasks {
    pub count: usize,
    pub min_goals: usize,
    pub max_goals: usize,
}

impl Default for RandomTasks {
    fn default() -> Self {
        Self {
            count: 5,
            min_goals: 3,
            max_goals: 8,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timeouts {
    pub adapt_secs: f64,
    pub trace_secs: f64,
    pub attempts: u32,
}

impl Default for Timeouts {
    fn default() -> Self {
        Self {
            adapt_secs: 900.0,
            trace_secs: 120.0,
            attempts: 3,
        }
    }
}

impl TaskSequence {
    /// Parses a task-sequence TOML; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> anyhow::Result<Self> {
        let seq: TaskSequence =
            toml::from_str(text).with_context(|| format!("task sequence {origin}"))?;
        seq.check()
            .with_context(|| format!("task sequence {origin}"))?;
        Ok(seq)
    }

    /// Reads a file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading task sequence {}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The embedded default.
    pub fn embedded() -> Self {
        Self::parse(DEFAULT_TASKS_TOML, "(embedded)").expect("the embedded task sequence parses")
    }

    /// Checks every field (what `parse` runs; again after a command-line override).
    pub fn check(&self) -> anyhow::Result<()> {
        let a = &self.agent;
        anyhow::ensure!(
            a.noise.is_finite() && (0.0..=10.0).contains(&a.noise),
            "agent.noise must be in [0, 10], got {}",
            a.noise
        );
        anyhow::ensure!(
            a.rate_hz.is_finite() && a.rate_hz >= 0.0,
            "agent.rate_hz must be >= 0, got {}",
            a.rate_hz
        );
        anyhow::ensure!(
            (1..=100_000).contains(&a.max_steps),
            "agent.max_steps must be in 1..=100000, got {}",
            a.max_steps
        );
        anyhow::ensure!(a.observe_every >= 1, "agent.observe_every must be >= 1");
        anyhow::ensure!(
            self.random.count <= MAX_RANDOM_TASKS,
            "random.count must be at most {MAX_RANDOM_TASKS}, got {}",
            self.random.count
        );
        anyhow::ensure!(
            gdgr_core::consts::is_agent_name(
                &a.name_for_task((self.tasks.len() + self.random.count).saturating_sub(1))
            ),
            "agent.name {:?}: use 1 to {} letters, digits, '-', '_' or '.' (and at most one \
             \"{{task}}\", the task's number)",
            a.name,
            gdgr_core::consts::MAX_AGENT_NAME
        );
        let r = &self.random;
        anyhow::ensure!(
            2 <= r.min_goals && r.min_goals <= r.max_goals && r.max_goals <= gdgr_msg::MAX_GOALS,
            "random: need 2 <= min_goals <= max_goals <= {}, got {}..{}",
            gdgr_msg::MAX_GOALS,
            r.min_goals,
            r.max_goals
        );
        let t = &self.timeouts;
        anyhow::ensure!(
            t.adapt_secs > 0.0 && t.trace_secs > 0.0 && t.attempts >= 1,
            "timeouts: adapt_secs and trace_secs must be > 0 and attempts >= 1"
        );
        anyhow::ensure!(
            !self.tasks.is_empty() || r.count > 0,
            "the sequence has no task: list [[task]] tables or set random.count"
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_file_parses_and_defaults_match_the_file() {
        let seq = TaskSequence::embedded();
        assert_eq!(seq.tasks.len(), 5);
        assert_eq!(seq.agent, AgentConfig::default());
        assert_eq!(seq.random, RandomTasks::default());
        assert_eq!(seq.timeouts, Timeouts::default());
        assert_eq!(
            (seq.map.as_str(), seq.seed),
            (default_map().as_str(), default_seed())
        );
        let on_disk = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../..")
                .join(DEFAULT_TASKS_FILE),
        )
        .unwrap();
        assert_eq!(on_disk, DEFAULT_TASKS_TOML);
    }

    #[test]
    fn agent_names_may_number_a_new_agent_per_task() {
        let seq =
            |name: &str| TaskSequence::parse(&format!("[agent]\nname = \"{name}\"\n"), "(test)");
        let one = seq("robot-w").unwrap();
        assert_eq!(one.agent.name_for_task(0), "robot-w");
        assert_eq!(one.agent.name_for_task(7), "robot-w");
        let each = seq("robot-w-{task}").unwrap();
        assert_eq!(each.agent.name_for_task(0), "robot-w-1");
        assert_eq!(each.agent.name_for_task(7), "robot-w-8");
        for bad in ["a-{task}-{task}", "{tasks}", "a b"] {
            let e = seq(bad).unwrap_err();
            assert!(format!("{e:#}").contains("agent.name"), "{bad}: {e:#}");
        }
        // the longest substitution (the last task's number; 5 random tasks by default) must fit
        let long = "x".repeat(gdgr_core::consts::MAX_AGENT_NAME - 1) + "{task}";
        assert!(seq(&long).is_ok());
        let too_long = "x".repeat(gdgr_core::consts::MAX_AGENT_NAME) + "{task}";
        assert!(seq(&too_long).is_err());
    }

    #[test]
    fn bad_files_name_the_field() {
        let e = TaskSequence::parse(
            "map = \"four_rooms\"\n[agent]\nnoise = -1\n[random]\ncount = 1",
            "t",
        )
        .unwrap_err();
        assert!(format!("{e:#}").contains("agent.noise"), "{e:#}");
        let e = TaskSequence::parse("colour = 3", "t").unwrap_err();
        assert!(format!("{e:#}").contains("colour"), "{e:#}");
        let e = TaskSequence::parse("[random]\ncount = 0", "t").unwrap_err();
        assert!(format!("{e:#}").contains("no task"), "{e:#}");
    }

    #[test]
    fn a_huge_random_count_is_refused_not_planned_forever() {
        // Found by `gdgr fuzz --target tasks` (case 2725 of seed 20261217): the shipped file
        // with `count = 18446744073709551615` passed the check and `plan` looped for ever.
        let text = DEFAULT_TASKS_TOML.replace("count = 5", "count = 18446744073709551615");
        assert_ne!(text, DEFAULT_TASKS_TOML);
        let e = TaskSequence::parse(&text, "t").unwrap_err();
        assert!(format!("{e:#}").contains("random.count"), "{e:#}");
        let at_most = format!("[random]\ncount = {MAX_RANDOM_TASKS}");
        assert!(TaskSequence::parse(&at_most, "t").is_ok());
    }
}
