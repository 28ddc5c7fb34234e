//! `Store::check`: decode every record of every tree, check the references between them, report.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};

use crate::error::{Result, StoreError};
use crate::keys;
use crate::records::*;
use crate::store::*;

/// Records and bytes of one tree.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TreeCount {
    pub tree: String,
    pub records: u64,
    /// Bytes of the values.
    pub bytes: u64,
}

/// A record that cannot be decoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadRecord {
    pub tree: String,
    pub key_hex: String,
    /// The key decoded for people ("domain ..., GC v1, goal (1.000,2.000)").
    pub key: String,
    pub error: String,
}

/// The result of [`Store::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct CheckReport {
    pub path: PathBuf,
    /// `None`: the directory holds no gdgr metadata (empty).
    pub schema_version: Option<u32>,
    pub expected_schema: u32,
    pub trees: Vec<TreeCount>,
    /// Trees that schema v1 does not know (sled's default tree excluded).
    pub unknown_trees: Vec<String>,
    pub undecodable: Vec<BadRecord>,
    /// Broken references between records (a weight without metadata, a task's missing record...).
    pub problems: Vec<String>,
    /// Not damage, but worth knowing (e.g. a domain whose dynamics hash this build computes
    /// differently: its policies were made under other physics constants).
    pub warnings: Vec<String>,
    /// False when records were not decoded (schema version differs: migrate first).
    pub decoded: bool,
    /// The refused decisions of the task records, by reason (reasons with none left out).
    pub refusals: Vec<(RefusalReason, u64)>,
    /// Records read through a reader of an older format of their kind (not damage).
    pub older_formats: Vec<FormatCount>,
    /// What sled's recovery dropped, found by the ledger (see [`crate::ledger`]): which tree, how
    /// many records, which tasks and policies.
    pub lost: Vec<String>,
    /// Remarks of the ledger comparison that are not loss.
    pub ledger_notes: Vec<String>,
    /// sled's own files that fail their checks (a blob's CRC): where sled's recovery lost data.
    pub sled_files: Vec<String>,
}

/// Records of one tree in one older record format (see [`crate::legacy`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FormatCount {
    pub tree: String,
    pub format: u8,
    /// The format this build writes.
    pub current: u8,
    pub records: u64,
}

impl CheckReport {
    /// No undecodable record, no broken reference, and the current schema.
    pub fn is_ok(&self) -> bool {
        self.undecodable.is_empty()
            && self.problems.is_empty()
            && self.lost.is_empty()
            && self
                .schema_version
                .is_none_or(|v| v == self.expected_schema)
    }

    pub fn records(&self, tree: &str) -> u64 {
        self.trees
            .iter()
            .find(|t| t.tree == tree)
            .map_or(0, |t| t.records)
    }
}

impl fmt::Display for CheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "store {}", self.path.display())?;
        match self.schema_version {
            Some(v) if v == self.expected_schema => writeln!(f, "schema v{v} (current)")?,
            Some(v) => writeln!(
                f,
                "schema v{v}, this gdgr reads v{}: {}",
                self.expected_schema,
                if v < self.expected_schema {
                    format!("run `gdgr store migrate --state {}`", self.path.display())
                } else {
                    "written by a newer gdgr".into()
                }
            )?,
            None if !self.lost.is_empty() => writeln!(f, "unreadable")?,
            None => writeln!(f, "empty (no gdgr metadata)")?,
        }
        writeln!(f, "{:<22} {:>10} {:>14}", "tree", "records", "bytes")?;
        for t in &self.trees {
            writeln!(f, "{:<22} {:>10} {:>14}", t.tree, t.records, t.bytes)?;
        }
        for t in &self.unknown_trees {
            writeln!(f, "unknown tree {t:?} (left alone)")?;
        }
        if !self.decoded && self.schema_version.is_some() {
            writeln!(f, "records not decoded: the schema version differs")?;
        }
        if self.undecodable.is_empty() {
            writeln!(f, "undecodable records: none")?;
        } else {
            writeln!(f, "undecodable records: {}", self.undecodable.len())?;
            for b in &self.undecodable {
                writeln!(f, "  {}[{}] ({}): {}", b.tree, b.key_hex, b.key, b.error)?;
            }
        }
        if self.problems.is_empty() {
            writeln!(f, "broken references: none")?;
        } else {
            writeln!(f, "broken references: {}", self.problems.len())?;
            for p in &self.problems {
                writeln!(f, "  {p}")?;
            }
        }
        if self.decoded {
            let n: u64 = self.refusals.iter().map(|r| r.1).sum();
            let each: Vec<String> = self
                .refusals
                .iter()
                .map(|(r, n)| format!("{r} {n}"))
                .collect();
            match n {
                0 => writeln!(f, "refused decisions: none")?,
                n => writeln!(f, "refused decisions: {n} ({})", each.join(", "))?,
            }
        }
        for o in &self.older_formats {
            writeln!(
                f,
                "{}: {} records in format {} (read as format {}; rewritten in it when next written)",
                o.tree, o.records, o.format, o.current
            )?;
        }
        if self.lost.is_empty() {
            if self.decoded {
                writeln!(f, "lost records (ledger): none")?;
            }
        } else {
            writeln!(
                f,
                "lost records (ledger): sled's recovery dropped committed data"
            )?;
            for l in &self.lost {
                writeln!(f, "  {l}")?;
            }
            writeln!(
                f,
                "  recover: `gdgr store repair --state {}` restores the newest good backup",
                self.path.display()
            )?;
        }
        for n in &self.sled_files {
            writeln!(f, "sled file: {n}")?;
        }
        for n in &self.ledger_notes {
            writeln!(f, "note: {n}")?;
        }
        for w in &self.warnings {
            writeln!(f, "warning: {w}")?;
        }
        write!(f, "{}", if self.is_ok() { "OK" } else { "NOT OK" })
    }
}

impl Store {
    /// Checks the store at `dir` without writing to it: copies its files (under sled's lock, so
    /// no owner starts meanwhile) to a private temporary folder, opens the copy, decodes every
    /// record of every tree and reports counts, undecodable records, broken references and what
    /// sled's recovery dropped (the ledger, see [`crate::ledger`]). Works on stores of another
    /// schema version (reports the version, skips decoding). Fails with `Locked` while another
    /// process owns the store: ask that process (see [`Store::verify`]).
    pub fn check(dir: impl AsRef<Path>) -> Result<CheckReport> {
        let path = dir.as_ref().to_path_buf();
        if !path.join("db").exists() && !path.join("conf").exists() {
            if path.join(MARKER_FILE).exists() {
                let mut r = CheckReport::empty(&path);
                r.lost.push(crate::store::empty_but_initialised(&path));
                return Ok(r);
            }
            return Err(StoreError::Missing {
                path,
                reason: "no sled database (conf/db files) there".into(),
            });
        }
        let copy = crate::backup::private_copy(&path)?;
        // before sled's recovery, which deletes what it cannot use
        let blob_notes = crate::ledger::blob_crc_failures(copy.path());
        let db = match open_sled(copy.path(), 64 << 20) {
            Ok(db) => db,
            Err(StoreError::Open { reason, .. }) => {
                let mut r = CheckReport::empty(&path);
                r.lost
                    .push(format!("sled cannot recover the database: {reason}"));
                r.sled_files = blob_notes;
                return Ok(r);
            }
            Err(e) => return Err(e),
        };
        let mut r = check_db(&db, copy.path(), &path)?;
        drop(db);
        r.sled_files = blob_notes;
        Ok(r)
    }

    /// [`Store::check`] on this open store (for the owner process, e.g. on a request).
    /// Holds the writers off while it reads (the counters and the trees must agree).
    pub fn verify(&self) -> Result<CheckReport> {
        let _q = self.quiesce();
        check_db(&self.db, &self.path, &self.path)
    }
}

struct Ctx<'a> {
    db: &'a sled::Db,
    path: &'a Path,
    undecodable: Vec<BadRecord>,
    problems: Vec<String>,
    older_formats: BTreeMap<(&'static str, u8), (u8, u64)>,
}

impl Ctx<'_> {
    fn bad(&mut self, tree: &str, k: &[u8], error: String) {
        self.undecodable.push(BadRecord {
            tree: tree.to_string(),
            key_hex: keys::hex(k),
            key: keys::describe_key(tree, k),
            error,
        });
    }

    fn tree(&self, name: &str) -> Result<sled::Tree> {
        self.db
            .open_tree(name)
            .map_err(StoreError::sled(self.path, "opening a tree"))
    }

    /// Every (key, decoded record) of a tree; undecodable ones are reported and skipped.
    fn records<T: Record>(&mut self) -> Result<Vec<(Vec<u8>, T)>> {
        let mut out = Vec::new();
        for kv in self.tree(T::TREE)?.iter() {
            let (k, v) = kv.map_err(StoreError::sled(self.path, "scanning"))?;
            match decode_raw::<T>(&k, &v) {
                Ok(r) => {
                    if let Some(&f) = v.first().filter(|&&f| f != T::FORMAT) {
                        self.older_formats
                            .entry((T::TREE, f))
                            .or_insert((T::FORMAT, 0))
                            .1 += 1;
                    }
                    out.push((k.to_vec(), r))
                }
                Err(e) => self.bad(T::TREE, &k, e),
            }
        }
        Ok(out)
    }

    fn raw(&self, name: &str) -> Result<BTreeMap<Vec<u8>, sled::IVec>> {
        self.tree(name)?
            .iter()
            .map(|kv| {
                kv.map(|(k, v)| (k.to_vec(), v))
                    .map_err(StoreError::sled(self.path, "scanning"))
            })
            .collect()
    }
}

pub(crate) fn count_trees(db: &sled::Db, path: &Path) -> Result<(Vec<TreeCount>, Vec<String>)> {
    let mut counts = Vec::new();
    let names: Vec<String> = db
        .tree_names()
        .into_iter()
        .map(|n| String::from_utf8_lossy(&n).into_owned())
        .filter(|n| n != "__sled__default")
        .collect();
    for name in TREES {
        if !names.iter().any(|n| n == name) {
            continue;
        }
        let t = db
            .open_tree(name)
            .map_err(StoreError::sled(path, "opening a tree"))?;
        let (mut records, mut bytes) = (0u64, 0u64);
        for kv in t.iter() {
            let (_, v) = kv.map_err(StoreError::sled(path, "scanning"))?;
            records += 1;
            bytes += v.len() as u64;
        }
        counts.push(TreeCount {
            tree: name.to_string(),
            records,
            bytes,
        });
    }
    let unknown = names
        .into_iter()
        .filter(|n| !TREES.contains(&n.as_str()))
        .collect();
    Ok((counts, unknown))
}

impl CheckReport {
    fn empty(path: &Path) -> Self {
        CheckReport {
            path: path.to_path_buf(),
            schema_version: None,
            expected_schema: SCHEMA_VERSION,
            trees: Vec::new(),
            unknown_trees: Vec::new(),
            undecodable: Vec::new(),
            problems: Vec::new(),
            warnings: Vec::new(),
            decoded: false,
            refusals: Vec::new(),
            older_formats: Vec::new(),
            lost: Vec::new(),
            ledger_notes: Vec::new(),
            sled_files: Vec::new(),
        }
    }
}

/// Checks the open database `db`, whose files (marker, ledger file) are in `files`; messages
/// name the store `path`.
pub(crate) fn check_db(db: &sled::Db, files: &Path, path: &Path) -> Result<CheckReport> {
    let mut report = CheckReport::empty(path);
    let initialised =
        files.join(MARKER_FILE).exists() || files.join(crate::ledger::LEDGER_FILE).exists();
    let (trees, unknown_trees) = match count_trees(db, path) {
        Ok(t) => t,
        Err(StoreError::Sled { op, source, .. }) => {
            report.lost.push(format!(
                "sled cannot read the database while {op}: {source}"
            ));
            return Ok(report);
        }
        Err(e) => return Err(e),
    };
    report.trees = trees;
    report.unknown_trees = unknown_trees;
    let layout = match read_layout(db, path) {
        Err(StoreError::NotAStore { reason, .. }) if initialised => {
            report.lost.push(format!(
                "sled recovered a meta tree without the store's metadata ({reason})"
            ));
            return Ok(report);
        }
        other => other?,
    };
    match layout {
        Layout::Empty => {
            if initialised {
                report.lost.push(crate::store::empty_but_initialised(files));
            }
            return Ok(report);
        }
        Layout::Version(v) => {
            report.schema_version = Some(v);
            if v != SCHEMA_VERSION {
                return Ok(report);
            }
        }
    }
    let mut cx = Ctx {
        db,
        path,
        undecodable: Vec::new(),
        problems: Vec::new(),
        older_formats: BTreeMap::new(),
    };
    let mut warnings = Vec::new();

    // meta counters
    let meta = cx.raw(META)?;
    let counter = |cx: &mut Ctx, k: &[u8]| -> Option<u64> {
        match meta.get(k) {
            None => {
                cx.problems.push(format!(
                    "meta: counter {:?} is missing",
                    String::from_utf8_lossy(k)
                ));
                None
            }
            Some(v) => match <[u8; 8]>::try_from(v.as_ref()) {
                Ok(b) => Some(u64::from_be_bytes(b)),
                Err(_) => {
                    cx.bad(
                        META,
                        k,
                        format!("{} bytes, expected an 8-byte counter", v.len()),
                    );
                    None
                }
            },
        }
    };
    let next_task = counter(&mut cx, crate::store::meta_keys::NEXT_TASK_ID);
    let exp_head = counter(&mut cx, crate::store::meta_keys::EXP_HEAD);
    let exp_next = counter(&mut cx, crate::store::meta_keys::EXP_NEXT);
    let exp_bytes = counter(&mut cx, crate::store::meta_keys::EXP_BYTES);

    // domains
    let mut domains = BTreeSet::new();
    for (k, d) in cx.records::<DomainRecord>()? {
        if keys::parse_u64(&k) != Some(d.id.0) {
            cx.bad(
                DOMAINS,
                &k,
                format!("the record is domain {}, not its key", d.id),
            );
            continue;
        }
        match d.recompute_id() {
            Ok(id) if id == d.id => {}
            Ok(id) => warnings.push(format!(
                "domain {} ({}): this build computes dynamics hash {id}; its policies were made under other physics constants",
                d.id, d.name
            )),
            Err(e) => cx.problems.push(format!("domain {} ({}): {e}", d.id, d.name)),
        }
        domains.insert(d.id);
    }

    // GC policies and weights
    let mut gcs = BTreeSet::new();
    let gc_weights = cx.raw(GC_WEIGHTS)?;
    for (k, m) in cx.records::<GcPolicyMeta>()? {
        if keys::parse_gc_key(&k) != Some((m.domain, m.version)) {
            cx.bad(
                GC_POLICIES,
                &k,
                format!(
                    "the record is domain {} v{}, not its key",
                    m.domain, m.version
                ),
            );
            continue;
        }
        if !domains.contains(&m.domain) {
            cx.problems.push(format!(
                "GC policy {} v{}: its domain is not stored",
                m.domain, m.version
            ));
        }
        match gc_weights.get(&k) {
            None => cx.problems.push(format!(
                "GC policy {} v{}: its weights are missing",
                m.domain, m.version
            )),
            Some(w) if w.len() as u64 != m.weights_len || weights_digest(w) != m.weights_digest => {
                cx.bad(
                    GC_WEIGHTS,
                    &k,
                    format!(
                        "{} bytes / digest {:016x}, metadata says {} / {:016x}",
                        w.len(),
                        weights_digest(w),
                        m.weights_len,
                        m.weights_digest
                    ),
                )
            }
            Some(_) => {}
        }
        gcs.insert((m.domain, m.version));
    }
    for k in gc_weights.keys() {
        if !keys::parse_gc_key(k).is_some_and(|g| gcs.contains(&g)) {
            cx.problems.push(format!(
                "{GC_WEIGHTS}[{}]: weights without GC metadata",
                keys::hex(k)
            ));
        }
    }

    // tasks (ids first: other records refer to them)
    let tasks = cx.records::<TaskRecord>()?;
    let mut refusals = BTreeMap::new();
    for (k, t) in &tasks {
        for (i, d) in t.decisions.iter().enumerate() {
            if let Some(why) = d.mismatch() {
                cx.bad(TASKS, k, format!("decision {i}: {why}"));
            }
            if let Some(r) = d.refusal {
                *refusals.entry(r.code()).or_insert(0u64) += 1;
            }
        }
    }
    report.refusals = RefusalReason::ALL
        .iter()
        .filter_map(|&r| refusals.get(&r.code()).map(|&n| (r, n)))
        .collect();
    let task_ids: BTreeSet<u64> = tasks
        .iter()
        .filter_map(|(k, _)| keys::parse_u64(k))
        .collect();
    if let (Some(next), Some(&max)) = (next_task, task_ids.last())
        && next <= max
    {
        cx.problems
            .push(format!("meta next_task_id {next} but task {max} exists"));
    }
    let known_task = |t: Option<TaskId>| t.is_none_or(|t| task_ids.contains(&t.0));

    // goal evaluations
    let mut evals = BTreeSet::new();
    for (k, e) in cx.records::<GoalEval>()? {
        match keys::quantise(e.goal) {
            Ok(q) if keys::goal_key(e.domain, e.gc_version, q).as_slice() == k.as_slice() => {}
            _ => {
                cx.bad(
                    GOAL_EVALS,
                    &k,
                    format!(
                        "the record (domain {}, v{}, goal {}) does not match its key",
                        e.domain, e.gc_version, e.goal
                    ),
                );
                continue;
            }
        }
        if !gcs.contains(&(e.domain, e.gc_version)) {
            cx.problems.push(format!(
                "goal eval {}: its GC policy is not stored",
                keys::describe_key(GOAL_EVALS, &k)
            ));
        }
        if !known_task(e.source_task) {
            cx.problems.push(format!(
                "goal eval {}: source task {:?} is missing",
                keys::describe_key(GOAL_EVALS, &k),
                e.source_task
            ));
        }
        evals.insert(k);
    }

    // goal policies and weights
    let mut policies = BTreeSet::new();
    let gp_weights = cx.raw(GOAL_POLICY_WEIGHTS)?;
    for (k, m) in cx.records::<GoalPolicyMeta>()? {
        match keys::quantise(m.goal) {
            Ok(q)
                if keys::goal_key(m.domain, m.parent_gc_version, q).as_slice() == k.as_slice() => {}
            _ => {
                cx.bad(
                    GOAL_POLICIES,
                    &k,
                    "the record does not match its key".into(),
                );
                continue;
            }
        }
        let name = keys::describe_key(GOAL_POLICIES, &k);
        if !gcs.contains(&(m.domain, m.parent_gc_version)) {
            cx.problems.push(format!(
                "goal policy {name}: its parent GC policy is not stored"
            ));
        }
        if !known_task(m.source_task) {
            cx.problems.push(format!(
                "goal policy {name}: source task {:?} is missing",
                m.source_task
            ));
        }
        match gp_weights.get(&k) {
            None => cx
                .problems
                .push(format!("goal policy {name}: its weights are missing")),
            Some(w) if w.len() as u64 != m.weights_len || weights_digest(w) != m.weights_digest => {
                cx.bad(
                    GOAL_POLICY_WEIGHTS,
                    &k,
                    format!(
                        "{} bytes, metadata says {} (or digest differs)",
                        w.len(),
                        m.weights_len
                    ),
                )
            }
            Some(_) => {}
        }
        policies.insert(k);
    }
    for k in gp_weights.keys() {
        if !policies.contains(k) {
            cx.problems.push(format!(
                "{GOAL_POLICY_WEIGHTS}[{}]: weights without goal policy metadata",
                keys::hex(k)
            ));
        }
    }

    // adapted tasks: a done one must point at a stored task record
    for (k, a) in cx.records::<crate::adapted::AdaptedTask>()? {
        if keys::parse_u64(&k) != Some(a.wire_id) {
            cx.bad(
                ADAPTED_TASKS,
                &k,
                format!("the record is wire task {}, not its key", a.wire_id),
            );
            continue;
        }
        for (i, d) in a.task.decisions.iter().enumerate() {
            if let Some(why) = d.mismatch() {
                cx.bad(ADAPTED_TASKS, &k, format!("decision {i}: {why}"));
            }
        }
        if let crate::adapted::AdaptedState::Done { task } = a.state
            && !task_ids.contains(&task.0)
        {
            cx.problems.push(format!(
                "adapted task {}: done as task record {task}, which is not stored",
                a.wire_id
            ));
        }
    }

    // domain decisions: each names a stored domain (its key) and one of its GC versions
    for (k, d) in cx.records::<crate::domains::DomainDecision>()? {
        if k != crate::keys::domain_key(d.domain) {
            cx.bad(
                crate::store::DOMAIN_DECISIONS,
                &k,
                format!("the record is of domain {}, not its key", d.domain),
            );
        } else if !gcs.contains(&(d.domain, d.gc_version)) {
            cx.problems.push(format!(
                "domain decision of {}: served by GC v{}, which is not stored",
                d.domain, d.gc_version
            ));
        }
    }

    // observed agents: every demonstration belongs to an observer record that counts it
    let mut observer_demos = std::collections::BTreeMap::new();
    for (k, o) in cx.records::<crate::observers::ObserverRecord>()? {
        if k != o.agent.as_bytes() {
            cx.bad(
                crate::store::OBSERVERS,
                &k,
                format!("the record is agent {:?}, not its key", o.agent),
            );
            continue;
        }
        observer_demos.insert(o.agent.clone(), o.demos);
    }
    for (k, d) in cx.records::<crate::observers::Demonstration>()? {
        match observer_demos.get(&d.agent) {
            None => cx.problems.push(format!(
                "demonstration {} of agent {:?} has no observer record",
                d.seq, d.agent
            )),
            Some(&n) if d.seq >= n => cx.problems.push(format!(
                "demonstration {} of agent {:?}: its observer record counts only {n}",
                d.seq, d.agent
            )),
            Some(_) => {}
        }
        if let Err(e) = d.validate() {
            cx.bad(crate::store::DEMOS, &k, e.to_string());
        }
    }

    // experiences
    let (mut n_exp, mut exp_sum) = (0u64, 0u64);
    let exp_tree = cx.tree(EXPERIENCES)?;
    let mut exp_seqs = BTreeSet::new();
    for kv in exp_tree.iter() {
        let (k, v) = kv.map_err(StoreError::sled(path, "scanning"))?;
        n_exp += 1;
        exp_sum += v.len() as u64;
        match decode_raw::<Experience>(&k, &v) {
            Err(e) => cx.bad(EXPERIENCES, &k, e),
            Ok(x) => {
                if !known_task(x.source_task) {
                    cx.problems.push(format!(
                        "{}: source task {:?} is missing",
                        keys::describe_key(EXPERIENCES, &k),
                        x.source_task
                    ));
                }
                if !domains.contains(&x.domain) {
                    cx.problems.push(format!(
                        "{}: its domain {} is not stored",
                        keys::describe_key(EXPERIENCES, &k),
                        x.domain
                    ));
                }
            }
        }
        match keys::parse_u64(&k) {
            Some(s) => {
                if let (Some(h), Some(n)) = (exp_head, exp_next)
                    && !(h..n).contains(&s)
                {
                    cx.problems.push(format!(
                        "experience #{s} is outside the kept range {h}..{n}"
                    ));
                }
                exp_seqs.insert(s);
            }
            None => cx
                .problems
                .push(format!("{EXPERIENCES}[{}]: malformed key", keys::hex(&k))),
        }
    }
    if let (Some(h), Some(n), Some(b)) = (exp_head, exp_next, exp_bytes) {
        if n.saturating_sub(h) != n_exp {
            cx.problems.push(format!(
                "meta says experiences {h}..{n} ({}), the tree holds {n_exp}",
                n.saturating_sub(h)
            ));
        }
        if b != exp_sum {
            cx.problems.push(format!(
                "meta says {b} experience bytes, the tree holds {exp_sum}"
            ));
        }
    }

    // every task's products exist
    for (k, t) in &tasks {
        let Some(id) = keys::parse_u64(k) else {
            cx.problems
                .push(format!("{TASKS}[{}]: malformed key", keys::hex(k)));
            continue;
        };
        if !domains.contains(&t.domain) {
            cx.problems
                .push(format!("task {id}: its domain {} is not stored", t.domain));
        }
        for r in &t.products.goal_evals {
            if !evals.contains(keys::goal_key(t.domain, r.gc_version, r.goal_mm).as_slice()) {
                cx.problems.push(format!(
                    "task {id}: its goal evaluation (v{}, {:?} mm) is missing",
                    r.gc_version, r.goal_mm
                ));
            }
        }
        for r in &t.products.goal_policies {
            if !policies.contains(keys::goal_key(t.domain, r.gc_version, r.goal_mm).as_slice()) {
                cx.problems.push(format!(
                    "task {id}: its goal policy (v{}, {:?} mm) is missing",
                    r.gc_version, r.goal_mm
                ));
            }
        }
        let head = exp_head.unwrap_or(0);
        for s in t.products.first_experience
            ..t.products.first_experience + u64::from(t.products.experiences)
        {
            if s >= head && !exp_seqs.contains(&s) {
                cx.problems.push(format!(
                    "task {id}: its experience #{s} is missing (not trimmed: the head is {head})"
                ));
            }
        }
    }

    report.older_formats = cx
        .older_formats
        .iter()
        .map(|(&(tree, format), &(current, records))| FormatCount {
            tree: tree.to_string(),
            format,
            current,
            records,
        })
        .collect();
    report.undecodable = cx.undecodable;
    report.problems = cx.problems;
    report.warnings = warnings;
    report.decoded = true;
    match crate::ledger::verify(db, path, files) {
        Ok(lc) => {
            report.lost = lc.lost;
            report.ledger_notes = lc.notes;
            if lc.needs_counters {
                report.ledger_notes.push(
                    "the store has no ledger counters yet (written by an older gdgr): the next \
                     open of its owner counts its records once"
                        .into(),
                );
            }
        }
        Err(StoreError::Damaged { lost, .. }) => report.lost = lost,
        Err(e) => return Err(e),
    }
    Ok(report)
}
