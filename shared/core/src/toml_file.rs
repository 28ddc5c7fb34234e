//! The one reader of TOML files (settings, task sequences, learner presets, deployments): every
//! error names the file, the line and column, and the reason, as `FILE: line L, column C: WHY`.
//!
//! toml reports places as byte ranges; [`line_column`] turns them into 1-based lines and columns
//! (columns count characters). Values that parse but are out of range are refused after parsing
//! by each settings type's own check; [`invalid`] then points at the offending key
//! ([`key_span`]). An unknown key's error says which known key it is close to ("did you mean").

use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde::de::{DeserializeOwned, DeserializeSeed, IgnoredAny, MapAccess, Visitor};

/// A place in a text: 1-based line and column (the column counts characters).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Place {
    pub line: usize,
    pub column: usize,
}

impl fmt::Display for Place {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}, column {}", self.line, self.column)
    }
}

/// The line and column of byte offset `byte` of `text` (past the end: just after the last
/// character; inside a multi-byte character: that character).
pub fn line_column(text: &str, byte: usize) -> Place {
    let mut b = byte.min(text.len());
    while !text.is_char_boundary(b) {
        b -= 1;
    }
    let before = &text[..b];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    Place {
        line: before.matches('\n').count() + 1,
        column: before[line_start..].chars().count() + 1,
    }
}

/// A TOML file that could not be read or whose content is wrong.
#[derive(Debug, thiserror::Error)]
pub enum TomlError {
    /// The file could not be read (missing, a folder, no permission): the OS error says which.
    #[error("reading {}: {error}", .path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    /// Bad content: syntax, a wrong type, an unknown or missing key, a value out of range.
    /// `origin` is the file (or what the text came from, e.g. `--set`).
    #[error("{origin}: {}{reason}", PlacePrefix(*.place))]
    Content {
        origin: String,
        place: Option<Place>,
        reason: String,
    },
}

struct PlacePrefix(Option<Place>);

impl fmt::Display for PlacePrefix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(p) => write!(f, "{p}: "),
            None => Ok(()),
        }
    }
}

impl TomlError {
    /// Where in the file, when known.
    pub fn place(&self) -> Option<Place> {
        match self {
            Self::Read { .. } => None,
            Self::Content { place, .. } => *place,
        }
    }

    /// The reason alone (no file, no place).
    pub fn reason(&self) -> String {
        match self {
            Self::Read { error, .. } => error.to_string(),
            Self::Content { reason, .. } => reason.clone(),
        }
    }
}

/// Reads a file's text; a missing or unreadable file is an error naming it and the OS error.
pub fn read(path: &Path) -> Result<String, TomlError> {
    std::fs::read_to_string(path).map_err(|error| TomlError::Read {
        path: path.to_path_buf(),
        error,
    })
}

/// An error at byte range `span` of `text` (the whole text when `None`).
pub fn error_at(
    text: &str,
    origin: &str,
    span: Option<Range<usize>>,
    reason: impl Into<String>,
) -> TomlError {
    TomlError::Content {
        origin: origin.to_string(),
        place: span.map(|s| line_column(text, s.start)),
        reason: reason.into(),
    }
}

/// A toml parse or deserialization error of `text` as a [`TomlError`]: its span as a line and
/// column, its message on one line, with a "did you mean" for an unknown key.
pub fn from_toml_error(text: &str, origin: &str, e: &toml::de::Error) -> TomlError {
    let reason = match e.span() {
        Some(_) => e.message().trim().to_string(),
        // without a span toml's Display names the key path (`in `a.b``); keep it, on one line
        None => e
            .to_string()
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .collect::<Vec<_>>()
            .join("; "),
    };
    error_at(text, origin, e.span(), did_you_mean(&reason))
}

/// Parses a whole TOML document as `T`.
pub fn parse<T: DeserializeOwned>(text: &str, origin: &str) -> Result<T, TomlError> {
    toml::from_str(text).map_err(|e| from_toml_error(text, origin, &e))
}

/// Reads and parses a whole TOML file as `T`.
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T, TomlError> {
    let text = read(path)?;
    parse(&text, &path.display().to_string())
}

/// Parses the table `name` of a TOML document as `T` (`None` when the document has no such
/// key); the other keys of the document are not looked at beyond their syntax. Errors inside the
/// table keep their place in the document.
pub fn parse_table<T: DeserializeOwned>(
    text: &str,
    origin: &str,
    name: &str,
) -> Result<Option<T>, TomlError> {
    let de = toml::Deserializer::parse(text).map_err(|e| from_toml_error(text, origin, &e))?;
    OneTable::<T> {
        name,
        _t: std::marker::PhantomData,
    }
    .deserialize(de)
    .map_err(|e| from_toml_error(text, origin, &e))
}

/// Deserializes one key of a map as `T`, skipping the others.
struct OneTable<'n, T> {
    name: &'n str,
    _t: std::marker::PhantomData<T>,
}

impl<'de, T: Deserialize<'de>> DeserializeSeed<'de> for OneTable<'_, T> {
    type Value = Option<T>;
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Option<T>, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de, T: Deserialize<'de>> Visitor<'de> for OneTable<'_, T> {
    type Value = Option<T>;
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "a TOML document")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Option<T>, A::Error> {
        let mut out = None;
        while let Some(key) = map.next_key::<String>()? {
            if key == self.name {
                out = Some(map.next_value::<T>()?);
            } else {
                map.next_value::<IgnoredAny>()?;
            }
        }
        Ok(out)
    }
}

/// The byte range of the key at `path` in `text` (table names, keys, and indices into arrays of
/// tables, e.g. `["task", "1", "goals"]`); `None` when the text does not parse or has no such
/// key. With a path that goes deeper than the text, the deepest key found.
pub fn key_span(text: &str, path: &[&str]) -> Option<Range<usize>> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut found = None;
    let mut value: Option<&toml::de::DeValue> = None;
    let mut table = Some(doc.get_ref());
    for seg in path {
        if let Some(t) = table {
            let Some((k, v)) = t.iter().find(|(k, _)| &**k.get_ref() == *seg) else {
                break;
            };
            found = Some(k.span());
            value = Some(v.get_ref());
        } else if let (Some(toml::de::DeValue::Array(a)), Ok(i)) = (value, seg.parse::<usize>()) {
            let Some(v) = a.get(i) else {
                break;
            };
            found = Some(v.span());
            value = Some(v.get_ref());
        } else {
            break;
        }
        table = value.and_then(|v| v.as_table());
    }
    found
}

/// A value of `text` refused after parsing (out of range, inconsistent): the error points at the
/// key at `path` ([`key_span`]).
pub fn invalid(text: &str, origin: &str, path: &[&str], reason: impl Into<String>) -> TomlError {
    error_at(text, origin, key_span(text, path), reason)
}

/// A setting outside its allowed range: names the key, the value and what is allowed
/// (`gamma = 2: must be in (0, 1)`). Each settings type's check returns it; [`BadValue::in_text`]
/// places it in the file the settings came from.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key} = {value}: must be {allowed}")]
pub struct BadValue {
    /// The key, dotted below its table (`agent.noise`, `timeouts.attempts`).
    pub key: String,
    pub value: String,
    pub allowed: String,
}

impl BadValue {
    pub fn new(
        key: impl Into<String>,
        value: impl fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// The error in `text` (from `origin`), at the key: `table` is the path of the table the key
    /// is relative to (`[]` for the top level, `["paper"]` for a learner preset).
    pub fn in_text(&self, text: &str, origin: &str, table: &[&str]) -> TomlError {
        let path: Vec<&str> = table.iter().copied().chain(self.key.split('.')).collect();
        invalid(text, origin, &path, self.to_string())
    }
}

/// `Ok` when `ok`, else the [`BadValue`] (a shorthand for range checks).
pub fn ensure(
    ok: bool,
    key: &str,
    value: impl fmt::Display,
    allowed: &str,
) -> Result<(), BadValue> {
    if ok {
        Ok(())
    } else {
        Err(BadValue::new(key, value, allowed))
    }
}

/// serde's "unknown field `gama`, expected one of `a`, `b`, ..." with a "did you mean `gamma`?"
/// in place of the list when one known key is close to the unknown one (the list otherwise).
fn did_you_mean(reason: &str) -> String {
    let Some(rest) = reason.strip_prefix("unknown field `") else {
        return reason.to_string();
    };
    let Some((unknown, expected)) = rest.split_once('`') else {
        return reason.to_string();
    };
    let known: Vec<&str> = expected.split('`').skip(1).step_by(2).collect();
    match closest(unknown, &known) {
        Some(k) => format!("unknown key `{unknown}`: did you mean `{k}`?"),
        None => format!("unknown key `{unknown}`{expected}"),
    }
}

/// The candidate within edit distance 2 (at most a third of the word) of `word`, the nearest.
pub fn closest<'a>(word: &str, candidates: &[&'a str]) -> Option<&'a str> {
    let limit = (word.chars().count() / 3).clamp(1, 2);
    candidates
        .iter()
        .map(|c| (edit_distance(word, c), *c))
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// Levenshtein distance over characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != *cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct S {
        gamma: f32,
        count: u32,
    }

    #[test]
    fn byte_offsets_become_lines_and_columns() {
        let t = "a = 1\nbé = 2\n\nc";
        assert_eq!(line_column(t, 0), Place { line: 1, column: 1 });
        assert_eq!(line_column(t, 4), Place { line: 1, column: 5 });
        assert_eq!(line_column(t, 6), Place { line: 2, column: 1 });
        // after the two-byte 'é': column 3, and inside it: the character itself
        assert_eq!(line_column(t, 9), Place { line: 2, column: 3 });
        assert_eq!(line_column(t, 8), Place { line: 2, column: 2 });
        assert_eq!(line_column(t, 14), Place { line: 3, column: 1 });
        assert_eq!(line_column(t, 15), Place { line: 4, column: 1 });
        assert_eq!(line_column(t, 99), Place { line: 4, column: 2 });
        assert_eq!(line_column("", 3), Place { line: 1, column: 1 });
    }

    #[test]
    fn errors_name_file_line_column_and_reason() {
        let e = parse::<S>("gamma = 0.5\ncount = \"x\"\n", "f.toml").unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("f.toml: line 2, column 9: "), "{s}");
        assert!(s.contains("invalid type"), "{s}");
        assert!(!s.contains('\n'), "{s}");
        let e = parse::<S>("gamma = 0.5\ncount = 1\ngama = 2\n", "f.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.toml: line 3, column 1: unknown key `gama`: did you mean `gamma`?"
        );
        let e = parse::<S>("gamma = 0.5\ncount = 1\ncolour = 2\n", "f.toml").unwrap_err();
        let s = e.to_string();
        assert!(
            s.contains("unknown key `colour`, expected `gamma` or `count`"),
            "{s}"
        );
        let e = parse::<S>("count = 1\ngamma = [\n", "f.toml").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("f.toml: line 2, column 10: unclosed array"),
            "{e}"
        );
        let e = load::<S>(Path::new("/nonexistent/x.toml")).unwrap_err();
        let s = e.to_string();
        assert!(
            s.starts_with("reading /nonexistent/x.toml: ") && s.contains("os error 2"),
            "{s}"
        );
    }

    #[test]
    fn one_table_of_a_document_keeps_its_places() {
        let t = "[other]\nx = \"anything\"\n[mine]\ngamma = 0.5\ncount = 2\n";
        let s: Option<S> = parse_table(t, "f", "mine").unwrap();
        assert_eq!(
            s,
            Some(S {
                gamma: 0.5,
                count: 2
            })
        );
        assert_eq!(parse_table::<S>(t, "f", "absent").unwrap(), None);
        let e = parse_table::<S>("[mine]\ngamma = 0.5\ncount = -1\n", "f", "mine").unwrap_err();
        assert_eq!(e.place(), Some(Place { line: 3, column: 9 }), "{e}");
    }

    #[test]
    fn keys_are_found_for_errors_after_parsing() {
        let t = "seed = 1\n[agent]\nnoise = -1\n[[task]]\nname = \"a\"\n[[task]]\nname = \"b\"\ngoals = \"1x1\"\n";
        let at = |p: &[&str]| key_span(t, p).map(|s| line_column(t, s.start));
        assert_eq!(at(&["seed"]), Some(Place { line: 1, column: 1 }));
        assert_eq!(at(&["agent", "noise"]), Some(Place { line: 3, column: 1 }));
        assert_eq!(
            at(&["task", "1", "goals"]),
            Some(Place { line: 8, column: 1 })
        );
        assert_eq!(at(&["nothing"]), None);
        let e = invalid(t, "t.toml", &["agent", "noise"], "noise = -1: must be >= 0");
        assert_eq!(
            e.to_string(),
            "t.toml: line 3, column 1: noise = -1: must be >= 0"
        );
    }

    #[test]
    fn closest_key() {
        assert_eq!(closest("gama", &["gamma", "tau"]), Some("gamma"));
        assert_eq!(closest("tay", &["gamma", "tau"]), Some("tau"));
        assert_eq!(closest("colour", &["gamma", "tau"]), None);
    }
}
