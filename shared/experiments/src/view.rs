//! How an evaluation observes a trace, as the typed keys of its result rows: the [`Mode`]
//! (a prefix of the trace, or a sorted random subset of its steps) and the [`Level`] (the
//! observed fraction, one of [`LEVELS`], or every level pooled).

use std::fmt;

use serde::Serialize;

/// The observability levels of every evaluation.
pub const LEVELS: [f64; 5] = [0.1, 0.3, 0.5, 0.7, 1.0];

/// How much of a trace the recognizer sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The first steps of the trace, online observation so far.
    Prefix,
    /// A sorted random subset of the steps, with gaps.
    Subset,
}

impl Mode {
    pub const ALL: [Mode; 2] = [Mode::Prefix, Mode::Subset];

    pub fn name(self) -> &'static str {
        match self {
            Mode::Prefix => "prefix",
            Mode::Subset => "subset",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.name())
    }
}

/// The observability of a result row: one level's index into [`LEVELS`], or all pooled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Level {
    /// `LEVELS[i]`.
    At(usize),
    /// Every level of the row's mode pooled.
    Pooled,
}

impl Level {
    /// Each level of [`LEVELS`], in order.
    pub fn each() -> impl Iterator<Item = Level> {
        (0..LEVELS.len()).map(Level::At)
    }

    /// The observed fraction (`None` when pooled).
    pub fn fraction(self) -> Option<f64> {
        match self {
            Level::At(i) => LEVELS.get(i).copied(),
            Level::Pooled => None,
        }
    }

    pub fn is_pooled(self) -> bool {
        self == Level::Pooled
    }
}

/// As in the reports: the fraction, or "all" when pooled.
impl fmt::Display for Level {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.fraction() {
            Some(x) => f.pad(&x.to_string()),
            None => f.pad("all"),
        }
    }
}

/// In CSV and JSON: the fraction, or the string "all" when pooled.
impl Serialize for Level {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.fraction() {
            Some(x) => s.serialize_f64(x),
            None => s.serialize_str("all"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_show_as_fractions_and_pooled_as_all() {
        let shown: Vec<String> = Level::each().map(|l| l.to_string()).collect();
        assert_eq!(shown, ["0.1", "0.3", "0.5", "0.7", "1"]);
        assert_eq!(Level::Pooled.to_string(), "all");
        assert_eq!(Level::At(LEVELS.len()).fraction(), None);
        assert!(
            Level::Pooled > Level::At(4),
            "pooled rows sort after every level"
        );
        assert_eq!(format!("{:<7}|", Mode::Subset), "subset |");
    }
}
