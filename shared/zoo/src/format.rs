//! The zoo file format, `gdgr-zoo/1`: for map `M` and style `S`, `<dir>/M/S.csv` and
//! `<dir>/M/S.json`.
//!
//! - CSV, header exactly `trace,t,x,y,vx,vy,ax,ay`: one row per step, the state before the action
//!   and the action taken in it (the logger convention of Gymnasium and gr_libs: the state reached
//!   after the last action is not written). `trace` is the trace id, `t` counts steps from 0 within
//!   a trace, a trace's rows are contiguous. Floats are written with 5 decimals.
//! - JSON manifest: `format` ("gdgr-zoo/1"), `map`, `style`, `description`, `generator` (the
//!   command line), optional `simulator`, other top-level fields tolerated (and kept), and
//!   `traces`: one [`ZooTraceMeta`] per trace, whose unknown fields are an error.
//!
//! The CSV is read and written by the one trajectory reader and writer
//! ([`gdgr_core::trajectory`]), with this format's rules on top. [`read_set`] validates everything
//! and never panics on bad input: every error names the file, the CSV line (1 = the header) and
//! column where there is one, and what is wrong.

use std::collections::{HashMap, HashSet};
use std::fs;
use std::path::{Path, PathBuf};

use gdgr_core::trajectory::{
    Columns, Field, IdColumn, Precision, TrajectoryReader, TrajectoryRow, TrajectoryWriter,
};
use gdgr_core::{Cell, Goal, Maze};
use gdgr_recognize::Observation;
use gdgr_recognize::trace::Trace;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Result, ZooError};

/// The format string of this version.
pub const FORMAT: &str = "gdgr-zoo/1";
/// The CSV header, in this order.
pub const CSV_HEADER: [&str; 8] = ["trace", "t", "x", "y", "vx", "vy", "ax", "ay"];
/// An action component may exceed [-1, 1] by this much (rounding in other writers).
pub const ACTION_TOLERANCE: f32 = 1e-3;
/// Decimals of every float in the CSV.
pub const DECIMALS: usize = 5;

/// The manifest's top-level fields, everything in the JSON file but `traces`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZooManifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// Maze name (`four_rooms`, `obstacles`, ...).
    pub map: String,
    /// Agent style, also the file stem.
    pub style: String,
    /// What the agent is, in a sentence or two.
    pub description: String,
    /// The command line that wrote the set.
    pub generator: String,
    /// The simulator the traces were recorded in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulator: Option<String>,
    /// Any other top-level field, kept as read and written back.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, Value>,
}

/// One trace's entry in the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZooTraceMeta {
    /// The trace id, the CSV's `trace` column.
    pub id: u64,
    /// Standard deviation of the Gaussian action noise (0 for an agent's own stochasticity).
    pub noise: f32,
    /// `L1`..`L5` for the gr_libs tasks, `random` otherwise.
    pub task: String,
    /// Candidate goals, world metres. The true goal is the exact point the agent drove to.
    pub goals: Vec<[f32; 2]>,
    /// The cell of each goal, `[x, y]` = (column, row).
    pub goal_cells: Vec<[usize; 2]>,
    /// Index of the true goal in `goals`.
    pub truth: usize,
    /// Start position, world metres (the state of row `t = 0`).
    pub start: [f32; 2],
    /// The agent reached its goal within the step limit.
    pub success: bool,
    /// Rows written (actions taken).
    pub steps: usize,
    /// Seed of the episode (environment and agent).
    pub seed: u64,
}

impl ZooTraceMeta {
    /// The true goal, world metres (`goals[truth]`; `None` if `truth` is out of range).
    pub fn true_goal(&self) -> Option<[f32; 2]> {
        self.goals.get(self.truth).copied()
    }

    /// The candidate goals as [`Goal`]s.
    pub fn goal_points(&self) -> Vec<Goal> {
        self.goals.iter().map(|g| Goal(*g)).collect()
    }

    /// The goal cells as [`Cell`]s.
    pub fn cells(&self) -> Vec<Cell> {
        self.goal_cells
            .iter()
            .map(|c| Cell::new(c[0], c[1]))
            .collect()
    }
}

/// One observed trace: the logger rows. `states.len() == actions.len() == meta.steps`.
#[derive(Debug, Clone, PartialEq)]
pub struct ZooTrace {
    pub meta: ZooTraceMeta,
    /// `[x, y, vx, vy]` before each action.
    pub states: Vec<[f32; 4]>,
    /// The action taken in each state.
    pub actions: Vec<[f32; 2]>,
}

impl ZooTrace {
    /// A simulated [`Trace`] as zoo rows: its final state (after the last action) is dropped;
    /// `meta.steps`, `meta.success` and `meta.start` are taken from the trace.
    pub fn from_trace(mut meta: ZooTraceMeta, trace: &Trace) -> Self {
        let n = trace.actions.len().min(trace.states.len());
        meta.steps = n;
        meta.success = trace.success;
        meta.start = trace.start;
        Self {
            meta,
            states: trace.states[..n].to_vec(),
            actions: trace.actions[..n].to_vec(),
        }
    }

    /// Number of rows (steps).
    pub fn len(&self) -> usize {
        self.states.len()
    }

    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// The rows as recognizer observations: with their actions or state-only, with their step
    /// index or `step: None` ("the step after the previous").
    pub fn observations(&self, with_actions: bool, with_steps: bool) -> Vec<Observation> {
        self.states
            .iter()
            .zip(&self.actions)
            .enumerate()
            .map(|(t, (s, a))| Observation {
                step: with_steps.then_some(t as u64),
                state: *s,
                action: with_actions.then_some(*a),
            })
            .collect()
    }
}

/// One set: a map, a style, its traces in manifest order.
#[derive(Debug, Clone, PartialEq)]
pub struct ZooSet {
    pub manifest: ZooManifest,
    pub traces: Vec<ZooTrace>,
}

/// Traces, successes and rows at one noise level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseSummary {
    pub noise: f32,
    pub traces: usize,
    pub successes: usize,
    pub rows: usize,
}

impl NoiseSummary {
    pub fn success_rate(&self) -> f64 {
        if self.traces == 0 {
            0.0
        } else {
            self.successes as f64 / self.traces as f64
        }
    }
}

impl ZooSet {
    /// Total rows (steps) over all traces.
    pub fn rows(&self) -> usize {
        self.traces.iter().map(ZooTrace::len).sum()
    }

    /// Per noise level, in order of first appearance.
    pub fn by_noise(&self) -> Vec<NoiseSummary> {
        let mut out: Vec<NoiseSummary> = Vec::new();
        for t in &self.traces {
            let k = match out.iter().position(|s| s.noise == t.meta.noise) {
                Some(k) => k,
                None => {
                    out.push(NoiseSummary {
                        noise: t.meta.noise,
                        traces: 0,
                        successes: 0,
                        rows: 0,
                    });
                    out.len() - 1
                }
            };
            out[k].traces += 1;
            out[k].successes += usize::from(t.meta.success);
            out[k].rows += t.len();
        }
        out
    }
}

/// `<dir>/<map>/<style>.csv` and `.json`.
pub fn set_paths(dir: &Path, map: &str, style: &str) -> (PathBuf, PathBuf) {
    let d = dir.join(map);
    (
        d.join(format!("{style}.csv")),
        d.join(format!("{style}.json")),
    )
}

/// A map or style name usable as a path component: `[A-Za-z0-9][A-Za-z0-9._-]*`.
pub fn check_name(what: &'static str, name: &str) -> Result<()> {
    let ok = name
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphanumeric())
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if ok {
        Ok(())
    } else {
        Err(ZooError::Invalid {
            what,
            reason: format!(
                "{name:?} is not a valid name (letters, digits, '.', '_', '-', starting with a letter or digit)"
            ),
        })
    }
}

#[derive(Deserialize)]
struct ManifestFile {
    #[serde(flatten)]
    head: ZooManifest,
    traces: Vec<ZooTraceMeta>,
}

const RESERVED: [&str; 7] = [
    "format",
    "map",
    "style",
    "description",
    "generator",
    "simulator",
    "traces",
];

/// Checks the manifest's head and every trace entry; `Err` is the reason.
fn check_manifest(
    head: &ZooManifest,
    metas: &[&ZooTraceMeta],
    map: &str,
    style: &str,
) -> std::result::Result<(), String> {
    if head.format != FORMAT {
        return Err(format!("format is {:?}, expected {FORMAT:?}", head.format));
    }
    if head.map != map {
        return Err(format!(
            "map is {:?} but the file is in the folder of map {map:?}",
            head.map
        ));
    }
    if head.style != style {
        return Err(format!(
            "style is {:?} but the file is named for style {style:?}",
            head.style
        ));
    }
    if let Some(k) = head.extra.keys().find(|k| RESERVED.contains(&k.as_str())) {
        return Err(format!("extra field {k:?} shadows a field of the format"));
    }
    let maze = Maze::builtin(map).ok();
    let mut ids = HashSet::new();
    for (k, m) in metas.iter().enumerate() {
        if !ids.insert(m.id) {
            return Err(format!(
                "traces[{k}]: trace id {} appears more than once",
                m.id
            ));
        }
        check_meta(m, maze.as_ref()).map_err(|e| format!("traces[{k}] (trace {}): {e}", m.id))?;
    }
    Ok(())
}

fn finite2(p: [f32; 2]) -> bool {
    p[0].is_finite() && p[1].is_finite()
}

fn check_meta(m: &ZooTraceMeta, maze: Option<&Maze>) -> std::result::Result<(), String> {
    if !(m.noise.is_finite() && m.noise >= 0.0) {
        return Err(format!("noise {} must be a finite number >= 0", m.noise));
    }
    if m.task.is_empty() {
        return Err("task is empty (L1..L5 or random)".into());
    }
    let n = m.goals.len();
    if n < 2 {
        return Err(format!(
            "{n} goal{}: a recognition task needs at least 2",
            if n == 1 { "" } else { "s" }
        ));
    }
    if m.goal_cells.len() != n {
        return Err(format!("{n} goals but {} goal_cells", m.goal_cells.len()));
    }
    if let Some(i) = m.goals.iter().position(|g| !finite2(*g)) {
        return Err(format!("goal {i} {:?} is not finite", m.goals[i]));
    }
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (m.goals[i], m.goals[j]);
            if (a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6 {
                return Err(format!(
                    "duplicate goals: goals {i} and {j} are the same point ({}, {})",
                    a[0], a[1]
                ));
            }
            if m.goal_cells[i] == m.goal_cells[j] {
                let c = m.goal_cells[i];
                return Err(format!(
                    "duplicate goals: goals {i} and {j} are in the same cell ({}, {})",
                    c[0], c[1]
                ));
            }
        }
    }
    if m.truth >= n {
        return Err(format!(
            "truth {} is out of range: there are {n} goals (0..={})",
            m.truth,
            n - 1
        ));
    }
    if !finite2(m.start) {
        return Err(format!("start {:?} is not finite", m.start));
    }
    if let Some(maze) = maze {
        for (i, (g, c)) in m.goals.iter().zip(&m.goal_cells).enumerate() {
            let cell = Cell::new(c[0], c[1]);
            if maze.is_wall(cell) {
                return Err(format!(
                    "goal cell {i} ({}, {}) is a wall or outside {}",
                    c[0],
                    c[1],
                    maze.name()
                ));
            }
            if maze.world_to_cell(*g) != Some(cell) {
                return Err(format!(
                    "goal {i} ({}, {}) is not in its goal cell ({}, {})",
                    g[0], g[1], c[0], c[1]
                ));
            }
        }
        if maze.check_free("start", m.start, 0.0).is_err() {
            return Err(format!(
                "start ({}, {}) is not in a free cell of {}",
                m.start[0],
                m.start[1],
                maze.name()
            ));
        }
    }
    Ok(())
}

/// Checks one row; `Err` is (column, reason).
fn check_row(state: &[f32; 4], action: &[f32; 2]) -> std::result::Result<(), (usize, String)> {
    for (k, v) in state.iter().chain(action).enumerate() {
        if !v.is_finite() {
            return Err((k + 2, format!("{v} is not a finite number")));
        }
    }
    for (k, v) in action.iter().enumerate() {
        if v.abs() > 1.0 + ACTION_TOLERANCE {
            return Err((
                k + 6,
                format!("action {v} is outside [-1, 1] (tolerance {ACTION_TOLERANCE})"),
            ));
        }
    }
    Ok(())
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ZooError + '_ {
    move |source| ZooError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// One trace's contiguous rows in the CSV.
struct Block {
    id: u64,
    first_line: u64,
    last_line: u64,
    states: Vec<[f32; 4]>,
    actions: Vec<[f32; 2]>,
}

/// Reads the CSV through the trajectory reader, with the format's rules on top: the exact
/// header, every cell given, actions in range, each trace's rows contiguous from `t = 0`.
fn read_csv(path: &Path) -> Result<Vec<Block>> {
    let csv_err = |line: u64, reason: String| ZooError::Csv {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let reader = TrajectoryReader::open(path)?;
    if reader.header().is_empty() {
        return Err(csv_err(
            1,
            format!("empty file: expected the header {}", CSV_HEADER.join(",")),
        ));
    }
    check_header(reader.header()).map_err(|reason| csv_err(1, reason))?;
    let mut rows = reader.rows::<f32>()?;
    let layout = rows.layout().clone();
    let mut blocks: Vec<Block> = Vec::new();
    let mut seen: HashMap<u64, (u64, u64)> = HashMap::new();
    for row in &mut rows {
        let (line, row) = row?;
        let given = |f: Field, v: Option<u64>, what: &str| {
            v.ok_or_else(|| layout.field_error(line, f, format!("empty cell, expected {what}")))
        };
        let id = given(Field::Trace, row.trace, "a trace id")?;
        let t = given(Field::T, row.t, "a step index")?;
        let state = row.state();
        let action = row.action().ok_or_else(|| {
            layout.field_error(
                line,
                Field::Ax,
                "empty cells, expected the action taken (ax, ay)",
            )
        })?;
        check_row(&state, &action)
            .map_err(|(k, reason)| layout.field_error(line, Field::ALL[k], reason))?;
        match blocks.last_mut() {
            Some(b) if b.id == id => {
                let want = b.states.len() as u64;
                if t != want {
                    return Err(csv_err(
                        line,
                        format!(
                            "trace {id}: t = {t} but {want} was expected (t counts 0, 1, 2, ... within a trace)"
                        ),
                    ));
                }
                b.last_line = line;
                b.states.push(state);
                b.actions.push(action);
            }
            _ => {
                if let Some(b) = blocks.last() {
                    seen.insert(b.id, (b.first_line, b.last_line));
                }
                if let Some((a, b)) = seen.get(&id) {
                    return Err(csv_err(
                        line,
                        format!(
                            "trace {id} appears again after other traces (its rows are on lines {a}-{b}); a trace's rows must be contiguous"
                        ),
                    ));
                }
                if t != 0 {
                    return Err(csv_err(
                        line,
                        format!("trace {id} starts at t = {t}, expected t = 0"),
                    ));
                }
                blocks.push(Block {
                    id,
                    first_line: line,
                    last_line: line,
                    states: vec![state],
                    actions: vec![action],
                });
            }
        }
    }
    Ok(blocks)
}

/// The header exactly as written must be [`CSV_HEADER`].
fn check_header(header: &[String]) -> std::result::Result<(), String> {
    let found: Vec<&str> = header.iter().map(String::as_str).collect();
    if found == CSV_HEADER {
        return Ok(());
    }
    let want = CSV_HEADER.join(",");
    let missing: Vec<&str> = CSV_HEADER
        .iter()
        .copied()
        .filter(|c| !found.contains(c))
        .collect();
    let extra: Vec<&str> = found
        .iter()
        .copied()
        .filter(|c| !CSV_HEADER.contains(c))
        .collect();
    let plural = |v: &[&str]| if v.len() == 1 { "" } else { "s" };
    let mut what = Vec::new();
    if !missing.is_empty() {
        what.push(format!(
            "missing column{} {}",
            plural(&missing),
            missing.join(", ")
        ));
    }
    if !extra.is_empty() {
        what.push(format!(
            "extra column{} {}",
            plural(&extra),
            extra
                .iter()
                .map(|c| format!("{c:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if what.is_empty() {
        what.push("columns repeated or out of order".into());
    }
    Err(format!(
        "{}: the header must be exactly {want}, found {}",
        what.join("; "),
        found.join(",")
    ))
}

/// Reads and validates `<dir>/<map>/<style>.{csv,json}`.
pub fn read_set(dir: &Path, map: &str, style: &str) -> Result<ZooSet> {
    check_name("map", map)?;
    check_name("style", style)?;
    let (csv_path, json_path) = set_paths(dir, map, style);
    let text = fs::read_to_string(&json_path).map_err(io_err(&json_path))?;
    let file: ManifestFile = serde_json::from_str(&text).map_err(|source| ZooError::Json {
        path: json_path.clone(),
        source,
    })?;
    let metas: Vec<&ZooTraceMeta> = file.traces.iter().collect();
    check_manifest(&file.head, &metas, map, style).map_err(|reason| ZooError::Manifest {
        path: json_path.clone(),
        reason,
    })?;
    let blocks = read_csv(&csv_path)?;
    let csv_name = csv_path
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let json_name = json_path
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let mut by_id: HashMap<u64, Block> = HashMap::new();
    for b in blocks {
        let Some(meta) = file.traces.iter().find(|m| m.id == b.id) else {
            return Err(ZooError::Csv {
                path: csv_path.clone(),
                line: b.first_line,
                reason: format!("trace {} is not in the manifest {json_name}", b.id),
            });
        };
        if meta.steps != b.states.len() {
            return Err(ZooError::Csv {
                path: csv_path.clone(),
                line: b.last_line,
                reason: format!(
                    "trace {} has {} rows (lines {}-{}) but the manifest {json_name} says steps {}",
                    b.id,
                    b.states.len(),
                    b.first_line,
                    b.last_line,
                    meta.steps
                ),
            });
        }
        by_id.insert(b.id, b);
    }
    let mut traces = Vec::with_capacity(file.traces.len());
    for meta in file.traces {
        let (states, actions) = match by_id.remove(&meta.id) {
            Some(b) => (b.states, b.actions),
            None if meta.steps == 0 => (Vec::new(), Vec::new()),
            None => {
                return Err(ZooError::Manifest {
                    path: json_path.clone(),
                    reason: format!(
                        "trace {} (steps {}) has no rows in {csv_name}",
                        meta.id, meta.steps
                    ),
                });
            }
        };
        traces.push(ZooTrace {
            meta,
            states,
            actions,
        });
    }
    Ok(ZooSet {
        manifest: file.head,
        traces,
    })
}

fn check_set(set: &ZooSet) -> std::result::Result<(), String> {
    let metas: Vec<&ZooTraceMeta> = set.traces.iter().map(|t| &t.meta).collect();
    check_manifest(
        &set.manifest,
        &metas,
        &set.manifest.map,
        &set.manifest.style,
    )?;
    for t in &set.traces {
        let id = t.meta.id;
        if t.states.len() != t.actions.len() || t.states.len() != t.meta.steps {
            return Err(format!(
                "trace {id}: {} states and {} actions but steps {}",
                t.states.len(),
                t.actions.len(),
                t.meta.steps
            ));
        }
        for (k, (s, a)) in t.states.iter().zip(&t.actions).enumerate() {
            check_row(s, a)
                .map_err(|(c, r)| format!("trace {id}, t = {k}, {}: {r}", CSV_HEADER[c]))?;
        }
    }
    Ok(())
}

/// The manifest's JSON text: the head fields one per line, then one line per trace.
fn manifest_json(set: &ZooSet) -> serde_json::Result<String> {
    let m = &set.manifest;
    let mut fields: Vec<(&str, Value)> = vec![
        ("format", Value::from(m.format.as_str())),
        ("map", Value::from(m.map.as_str())),
        ("style", Value::from(m.style.as_str())),
        ("description", Value::from(m.description.as_str())),
        ("generator", Value::from(m.generator.as_str())),
    ];
    if let Some(s) = &m.simulator {
        fields.push(("simulator", Value::from(s.as_str())));
    }
    for (k, v) in &m.extra {
        fields.push((k.as_str(), v.clone()));
    }
    let mut s = String::from("{\n");
    for (k, v) in fields {
        s.push_str(&format!(
            " {}: {},\n",
            serde_json::to_string(k)?,
            serde_json::to_string(&v)?
        ));
    }
    if set.traces.is_empty() {
        s.push_str(" \"traces\": []\n}\n");
        return Ok(s);
    }
    s.push_str(" \"traces\": [\n");
    let lines: Vec<String> = set
        .traces
        .iter()
        .map(|t| serde_json::to_string(&t.meta).map(|j| format!("  {j}")))
        .collect::<serde_json::Result<_>>()?;
    s.push_str(&lines.join(",\n"));
    s.push_str("\n ]\n}\n");
    Ok(s)
}

/// The CSV text through the trajectory writer: [`CSV_HEADER`], floats with [`DECIMALS`] decimals.
fn csv_bytes(set: &ZooSet, path: &Path) -> Result<Vec<u8>> {
    let columns = Columns {
        id: Some(IdColumn::Trace),
        t: true,
        action: true,
    };
    let name = path.display().to_string();
    let mut w = TrajectoryWriter::new(Vec::new(), &name, columns, Precision::Decimals(DECIMALS))?;
    for t in &set.traces {
        for (k, (s, a)) in t.states.iter().zip(&t.actions).enumerate() {
            w.write(&TrajectoryRow::new(
                Some(t.meta.id),
                Some(k as u64),
                *s,
                Some(*a),
            ))?;
        }
    }
    Ok(w.finish()?)
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    fs::write(&tmp, bytes).map_err(io_err(&tmp))?;
    fs::rename(&tmp, path).map_err(io_err(path))
}

/// Writes `<dir>/<map>/<style>.{csv,json}` (each through a temporary file and a rename), after
/// checking the set as [`read_set`] would; an invalid set writes nothing.
pub fn write_set(dir: &Path, set: &ZooSet) -> Result<()> {
    let m = &set.manifest;
    check_name("map", &m.map)?;
    check_name("style", &m.style)?;
    let (csv_path, json_path) = set_paths(dir, &m.map, &m.style);
    check_set(set).map_err(|reason| ZooError::Manifest {
        path: json_path.clone(),
        reason: format!("refusing to write an invalid set: {reason}"),
    })?;
    let json = manifest_json(set).map_err(|source| ZooError::Json {
        path: json_path.clone(),
        source,
    })?;
    let csv = csv_bytes(set, &csv_path)?;
    let folder = dir.join(&m.map);
    fs::create_dir_all(&folder).map_err(io_err(&folder))?;
    write_atomic(&csv_path, &csv)?;
    write_atomic(&json_path, json.as_bytes())
}

/// The styles of `map` under `dir` (every `<style>.json` with its `<style>.csv`), sorted.
pub fn list_styles(dir: &Path, map: &str) -> Result<Vec<String>> {
    check_name("map", map)?;
    let folder = dir.join(map);
    let mut out = Vec::new();
    for entry in fs::read_dir(&folder).map_err(io_err(&folder))? {
        let entry = entry.map_err(io_err(&folder))?;
        let p = entry.path();
        if p.extension().is_some_and(|e| e == "json")
            && p.with_extension("csv").is_file()
            && let Some(stem) = p.file_stem().and_then(|s| s.to_str())
        {
            out.push(stem.to_string());
        }
    }
    out.sort();
    Ok(out)
}

/// The maps under `dir` with at least one style, sorted.
pub fn list_maps(dir: &Path) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir).map_err(io_err(dir))? {
        let entry = entry.map_err(io_err(dir))?;
        if !entry.path().is_dir() {
            continue;
        }
        let Some(name) = entry.file_name().to_str().map(str::to_string) else {
            continue;
        };
        if check_name("map", &name).is_ok() && !list_styles(dir, &name)?.is_empty() {
            out.push(name);
        }
    }
    out.sort();
    Ok(out)
}
