use std::path::PathBuf;

/// Errors of the domain layer. Every variant names what was wrong and where.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// `name` is where the map came from: its name, or `file PATH` for a map file.
    #[error("maze {name}: {reason}")]
    Maze { name: String, reason: String },
    /// A map refused at one place of its text (`column` 0: the whole line).
    #[error("maze {name}: line {line}{}: {reason}", if *.column > 0 { format!(", column {}", .column) } else { String::new() })]
    MazeAt {
        name: String,
        line: usize,
        column: usize,
        reason: String,
    },
    #[error(
        "maze {name}: line {line}, column {column}: unknown character {ch:?} (use '#' for a wall, '.' for a free cell)"
    )]
    MazeChar {
        name: String,
        line: usize,
        column: usize,
        ch: char,
    },
    #[error(
        "unknown maze {0:?}: built in are {known}; or give the path of an ASCII map file ('#' wall, '.' free)",
        known = crate::maze::builtin_names().join(", ")
    )]
    UnknownMaze(String),
    #[error("reading maze file {path}: {source}")]
    MazeFile {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{what} ({x}, {y}) is {why} in maze {maze}")]
    BadPoint {
        what: &'static str,
        x: f32,
        y: f32,
        why: &'static str,
        maze: String,
    },
    #[error("goal list {input:?}: item {index} ({item:?}): {reason}")]
    GoalSyntax {
        input: String,
        index: usize,
        item: String,
        reason: String,
    },
    #[error(
        "goal {second} {goal} repeats goal {first}: a task lists each candidate goal once (a copy splits the posterior)"
    )]
    DuplicateGoal {
        /// 1-based positions in the list.
        first: usize,
        second: usize,
        goal: crate::goal::Goal,
    },
    #[error(
        "{n} candidate goal{}: a recognition task needs {min} to {max} (with one there is nothing to recognize)",
        if *.n == 1 { "" } else { "s" }
    )]
    GoalCount { n: usize, min: usize, max: usize },
    #[error("{what} must be finite, got {value}")]
    NotFinite { what: &'static str, value: f32 },
    #[error("{what}: {reason}")]
    Invalid { what: &'static str, reason: String },
    #[error("config {path}: {source}")]
    Config {
        path: PathBuf,
        source: Box<toml::de::Error>,
    },
}

pub type Result<T, E = CoreError> = std::result::Result<T, E>;
