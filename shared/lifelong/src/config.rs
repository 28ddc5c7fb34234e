//! The task sequence file (`config/tasks/four_rooms.toml`), embedded as the default.

use std::path::Path;

use gdgr_core::toml_file::{self, BadValue, ensure};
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
    /// The file the sequence was read from, to place errors found later (a listed task's cells
    /// are checked against the maze when the plan is made).
    #[serde(skip)]
    pub source: Option<Source>,
}

/// Where a task sequence came from: its name (a path) and its text.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Source {
    pub origin: String,
    pub text: String,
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
    /// The task's domain: a built-in map name or an ASCII map file (a relative path is tried
    /// first beside the tasks file). Default: the sequence's `map`.
    #[serde(default)]
    pub map: Option<String>,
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
    /// Parses a task-sequence TOML; `origin` names it in errors, with the line and column.
    pub fn parse(text: &str, origin: &str) -> anyhow::Result<Self> {
        let mut seq: TaskSequence = toml_file::parse(text, origin)?;
        seq.check_values()
            .map_err(|e| e.in_text(text, origin, &[]))?;
        seq.source = Some(Source {
            origin: origin.to_string(),
            text: text.to_string(),
        });
        Ok(seq)
    }

    /// Reads a file (a missing one: the OS error).
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = toml_file::read(path)?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The folder of the file the sequence was read from (relative map paths are tried there
    /// first); `None` for the embedded sequence or a text without a file.
    pub fn base_dir(&self) -> Option<&Path> {
        let s = self.source.as_ref()?;
        if s.origin.starts_with('(') {
            return None;
        }
        Path::new(&s.origin).parent()
    }

    /// The embedded default.
    pub fn embedded() -> Self {
        Self::parse(DEFAULT_TASKS_TOML, "(embedded)").expect("the embedded task sequence parses")
    }

    /// An error about the key at `path` (e.g. `["task", "1", "goals"]`): at its line and column
    /// when the sequence came from a text, else naming the file or nothing.
    pub fn error_at(&self, path: &[&str], reason: impl Into<String>) -> anyhow::Error {
        match &self.source {
            Some(s) => toml_file::invalid(&s.text, &s.origin, path, reason).into(),
            None => anyhow::anyhow!(reason.into()),
        }
    }

    /// Checks every field (what `parse` runs; again after a command-line override).
    pub fn check(&self) -> anyhow::Result<()> {
        Ok(self.check_values()?)
    }

    /// [`TaskSequence::check`] as the [`BadValue`] (key, value, allowed range).
    pub fn check_values(&self) -> Result<(), BadValue> {
        let a = &self.agent;
        ensure(
            a.noise.is_finite() && (0.0..=10.0).contains(&a.noise),
            "agent.noise",
            a.noise,
            "in [0, 10]",
        )?;
        ensure(
            a.rate_hz.is_finite() && a.rate_hz >= 0.0,
            "agent.rate_hz",
            a.rate_hz,
            "a finite number >= 0 (0: as fast as the recognizer takes them)",
        )?;
        ensure(
            (1..=100_000).contains(&a.max_steps),
            "agent.max_steps",
            a.max_steps,
            "in 1..=100000",
        )?;
        ensure(
            a.observe_every >= 1,
            "agent.observe_every",
            a.observe_every,
            "at least 1",
        )?;
        ensure(
            self.random.count <= MAX_RANDOM_TASKS,
            "random.count",
            self.random.count,
            &format!("at most {MAX_RANDOM_TASKS}"),
        )?;
        ensure(
            gdgr_core::consts::is_agent_name(
                &a.name_for_task((self.tasks.len() + self.random.count).saturating_sub(1)),
            ),
            "agent.name",
            format!("{:?}", a.name),
            &format!(
                "1 to {} letters, digits, '-', '_' or '.' (and at most one \"{{task}}\", the \
                 task's number)",
                gdgr_core::consts::MAX_AGENT_NAME
            ),
        )?;
        let r = &self.random;
        let (min, max) = (gdgr_core::consts::MIN_TASK_GOALS, gdgr_msg::MAX_GOALS);
        ensure(
            (min..=max).contains(&r.min_goals),
            "random.min_goals",
            r.min_goals,
            &format!("in {min}..={max} (a recognition task needs at least {min} goals)"),
        )?;
        ensure(
            (r.min_goals..=max).contains(&r.max_goals),
            "random.max_goals",
            r.max_goals,
            &format!("in min_goals..={max} ({}..={max})", r.min_goals),
        )?;
        let t = &self.timeouts;
        for (key, v) in [
            ("timeouts.adapt_secs", t.adapt_secs),
            ("timeouts.trace_secs", t.trace_secs),
        ] {
            ensure(v.is_finite() && v > 0.0, key, v, "a finite number > 0")?;
        }
        ensure(
            t.attempts >= 1,
            "timeouts.attempts",
            t.attempts,
            "at least 1",
        )?;
        ensure(
            !self.tasks.is_empty() || r.count > 0,
            "random.count",
            r.count,
            "at least 1 when no [[task]] is listed (the sequence has no task)",
        )?;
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

    #[test]
    fn file_errors_name_line_column_key_value_and_range() {
        let e = |t: &str| format!("{:#}", TaskSequence::parse(t, "seq.toml").unwrap_err());
        assert_eq!(
            e("seed = 1\n[agent]\nnoise = -1\n"),
            "seq.toml: line 3, column 1: agent.noise = -1: must be in [0, 10]"
        );
        assert_eq!(
            e("[timeouts]\nattempts = 0\n"),
            "seq.toml: line 2, column 1: timeouts.attempts = 0: must be at least 1"
        );
        assert_eq!(
            e("[random]\nmin_goals = 1\n"),
            "seq.toml: line 2, column 1: random.min_goals = 1: must be in 2..=32 (a recognition \
             task needs at least 2 goals)"
        );
        assert_eq!(
            e("[agent]\nrate_hz = nan\n"),
            "seq.toml: line 2, column 1: agent.rate_hz = NaN: must be a finite number >= 0 (0: as \
             fast as the recognizer takes them)"
        );
        // syntax: the place and the reason, never just "task sequence F"
        let s = e("[[task]]\nname = \"F\"\ngoals = \"4x4,4x4\n");
        assert!(s.starts_with("seq.toml: line 3, column "), "{s}");
        assert!(s.contains("string"), "{s}");
        assert_eq!(
            e("[agent]\nnoize = 1\n"),
            "seq.toml: line 2, column 1: unknown key `noize`: did you mean `noise`?"
        );
        let missing = format!(
            "{:#}",
            TaskSequence::load(Path::new("/nonexistent/tasks.toml")).unwrap_err()
        );
        assert!(
            missing.contains("/nonexistent/tasks.toml") && missing.contains("os error 2"),
            "{missing}"
        );
    }
}
