//! The deployment file: what `gdgr-supervisor` runs (`config/default.toml`, field by field
//! documented there). One schema for everyone who writes or reads one: the supervisor reads it,
//! `gdgr train` builds its training deployment (learner + simulators) with it and writes it
//! ([`Deployment::to_toml`]).
//!
//! [`Deployment::default`] is the embedded default and equals that file (a test checks it); a
//! file may leave out any field, which then takes its default. Unknown fields and kinds are
//! refused, and [`Deployment::validate`] names the offending field.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use gdgr_msg::{MAX_CHILDREN, ProcessKind};
use serde::{Deserialize, Serialize};

use crate::restart::RestartPolicy;

/// The file the launch script passes when told nothing else.
pub const DEFAULT_CONFIG_PATH: &str = "config/default.toml";

/// The flags the supervisor passes to every child itself; a child's `args` may not repeat them.
pub const MANAGED_FLAGS: [&str; 5] = ["--prefix", "--instance", "--state", "--log-file", "--log"];

/// The flag that tells each recognizer worker how many there are: the supervisor passes
/// `--workers <count>` to every recognizer when `children.recognizer.count` is more than 1.
pub const WORKERS_FLAG: &str = "--workers";

/// The kinds of child, in start order (stop order is the reverse).
pub const START_ORDER: [ProcessKind; 5] = [
    ProcessKind::Adapter,
    ProcessKind::Learner,
    ProcessKind::Simulator,
    ProcessKind::Recognizer,
    // last: it carries the others' services to other hosts (off unless enabled)
    ProcessKind::Gateway,
];

/// A bad deployment: `what` names the field (or file and field, or the place in the TOML).
#[derive(Debug, thiserror::Error)]
#[error("{what}: {why}")]
pub struct DeploymentError {
    pub what: String,
    pub why: String,
}

fn bad(what: impl Into<String>, why: impl Into<String>) -> DeploymentError {
    DeploymentError {
        what: what.into(),
        why: why.into(),
    }
}

/// One kind of child.
#[derive(Debug, Clone, PartialEq)]
pub struct ChildGroup {
    pub kind: ProcessKind,
    pub enabled: bool,
    /// A file name in the bin dir, or a path.
    pub binary: String,
    pub count: u32,
    pub args: Vec<String>,
    /// This child exiting with code 0 ends the deployment (a job such as `gdgr train`): the
    /// supervisor then stops the others in order and exits 0. Only for a kind with count 1.
    pub finish: bool,
}

/// One child process of the deployment, in start order ([`Deployment::child_specs`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ChildSpec {
    pub kind: ProcessKind,
    pub instance: u32,
    /// As in [`ChildGroup::binary`].
    pub binary: String,
    pub args: Vec<String>,
    pub finish: bool,
}

/// The resolved deployment.
#[derive(Debug, Clone, PartialEq)]
pub struct Deployment {
    pub prefix: String,
    pub state_dir: PathBuf,
    /// Relative to `state_dir` unless absolute.
    pub log_dir: PathBuf,
    /// Relative to `log_dir` unless absolute.
    pub log_file: PathBuf,
    pub log_level: String,
    /// `None`: next to the supervisor's binary.
    pub bin_dir: Option<PathBuf>,
    pub heartbeat_timeout: Duration,
    pub drain_timeout: Duration,
    pub status_period: Duration,
    pub restart: RestartPolicy,
    /// In [`START_ORDER`].
    pub children: Vec<ChildGroup>,
}

impl Default for Deployment {
    fn default() -> Self {
        let group = |kind, binary: &str, count| ChildGroup {
            kind,
            enabled: true,
            binary: binary.into(),
            count,
            args: Vec::new(),
            finish: false,
        };
        Self {
            prefix: crate::DEFAULT_PREFIX.into(),
            state_dir: "gdgr-state".into(),
            log_dir: "logs".into(),
            log_file: "supervisor.log".into(),
            log_level: "info".into(),
            bin_dir: None,
            heartbeat_timeout: crate::HEARTBEAT_TIMEOUT,
            drain_timeout: Duration::from_secs(20),
            status_period: Duration::from_secs(1),
            restart: RestartPolicy {
                initial: Duration::from_millis(500),
                max: Duration::from_secs(30),
                multiplier: 2.0,
                limit: 5,
                window: Duration::from_secs(60),
            },
            children: vec![
                group(ProcessKind::Adapter, "gdgr-adapter", 1),
                group(ProcessKind::Learner, "gdgr-learner", 1),
                group(ProcessKind::Simulator, "gdgr-simulator", 2),
                group(ProcessKind::Recognizer, "gdgr-recognizer", 1),
                ChildGroup {
                    enabled: false,
                    ..group(ProcessKind::Gateway, "gdgr-gateway", 1)
                },
            ],
        }
    }
}

// What a file may hold: every field optional, merged over the defaults. Also what
// `Deployment::to_toml` writes (every field given).
#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawDeployment {
    prefix: Option<String>,
    state_dir: Option<PathBuf>,
    log_dir: Option<PathBuf>,
    log_file: Option<PathBuf>,
    log_level: Option<String>,
    bin_dir: Option<PathBuf>,
    heartbeat_timeout_ms: Option<u64>,
    drain_timeout_ms: Option<u64>,
    status_period_ms: Option<u64>,
    restart: Option<RawRestart>,
    children: Option<BTreeMap<String, RawChild>>,
}

#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawRestart {
    backoff_initial_ms: Option<u64>,
    backoff_max_ms: Option<u64>,
    backoff_multiplier: Option<f64>,
    limit: Option<u32>,
    window_secs: Option<u64>,
}

#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawChild {
    enabled: Option<bool>,
    binary: Option<String>,
    count: Option<u32>,
    args: Option<Vec<String>>,
    finish: Option<bool>,
}

/// The config name of a child kind (`[children.<name>]`, log file names).
pub fn kind_name(kind: ProcessKind) -> &'static str {
    match kind {
        ProcessKind::Simulator => "simulator",
        ProcessKind::Learner => "learner",
        ProcessKind::Adapter => "adapter",
        ProcessKind::Recognizer => "recognizer",
        ProcessKind::Supervisor => "supervisor",
        ProcessKind::Store => "store",
        ProcessKind::Cli => "cli",
        ProcessKind::Test => "test",
        ProcessKind::Gateway => "gateway",
    }
}

fn child_kind(name: &str) -> Option<ProcessKind> {
    START_ORDER.into_iter().find(|k| kind_name(*k) == name)
}

impl Deployment {
    /// Reads and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self, DeploymentError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| bad(path.display().to_string(), format!("cannot read: {e}")))?;
        Self::from_toml_str(&text)
            .map_err(|e| bad(format!("{}: {}", path.display(), e.what), e.why))
    }

    /// Parses and validates a TOML document (missing fields take their defaults).
    pub fn from_toml_str(text: &str) -> Result<Self, DeploymentError> {
        let raw: RawDeployment = toml::from_str(text).map_err(|e| {
            let what = e
                .span()
                .map(|s| gdgr_core::toml_file::line_column(text, s.start).to_string())
                .unwrap_or_else(|| "toml".into());
            bad(
                what,
                gdgr_core::toml_file::from_toml_error(text, "", &e).reason(),
            )
        })?;
        let mut c = Deployment::default();
        let ms = Duration::from_millis;
        if let Some(v) = raw.prefix {
            c.prefix = v;
        }
        if let Some(v) = raw.state_dir {
            c.state_dir = v;
        }
        if let Some(v) = raw.log_dir {
            c.log_dir = v;
        }
        if let Some(v) = raw.log_file {
            c.log_file = v;
        }
        if let Some(v) = raw.log_level {
            c.log_level = v;
        }
        if let Some(v) = raw.bin_dir {
            c.bin_dir = (!v.as_os_str().is_empty()).then_some(v);
        }
        if let Some(v) = raw.heartbeat_timeout_ms {
            c.heartbeat_timeout = ms(v);
        }
        if let Some(v) = raw.drain_timeout_ms {
            c.drain_timeout = ms(v);
        }
        if let Some(v) = raw.status_period_ms {
            c.status_period = ms(v);
        }
        if let Some(r) = raw.restart {
            if let Some(v) = r.backoff_initial_ms {
                c.restart.initial = ms(v);
            }
            if let Some(v) = r.backoff_max_ms {
                c.restart.max = ms(v);
            }
            if let Some(v) = r.backoff_multiplier {
                c.restart.multiplier = v;
            }
            if let Some(v) = r.limit {
                c.restart.limit = v;
            }
            if let Some(v) = r.window_secs {
                c.restart.window = Duration::from_secs(v);
            }
        }
        for (name, rc) in raw.children.unwrap_or_default() {
            let kind = child_kind(&name).ok_or_else(|| {
                bad(
                    format!("[children.{name}]"),
                    "unknown kind; known: adapter, learner, simulator, recognizer, gateway",
                )
            })?;
            let g = c
                .children
                .iter_mut()
                .find(|g| g.kind == kind)
                .expect("every START_ORDER kind has a default group");
            if let Some(v) = rc.enabled {
                g.enabled = v;
            }
            if let Some(v) = rc.binary {
                g.binary = v;
            }
            if let Some(v) = rc.count {
                g.count = v;
            }
            if let Some(v) = rc.args {
                g.args = v;
            }
            if let Some(v) = rc.finish {
                g.finish = v;
            }
        }
        c.validate()?;
        Ok(c)
    }

    /// Checks every field; the error names it.
    pub fn validate(&self) -> Result<(), DeploymentError> {
        gdgr_msg::names::validate_prefix(&self.prefix).map_err(|e| bad("prefix", e.to_string()))?;
        if self.state_dir.as_os_str().is_empty() {
            return Err(bad("state_dir", "must not be empty"));
        }
        if self.log_file.as_os_str().is_empty() {
            return Err(bad("log_file", "must not be empty"));
        }
        crate::logging::check_filter(&self.log_level).map_err(|e| bad("log_level", e))?;
        let hb = crate::HEARTBEAT_PERIOD;
        if self.heartbeat_timeout < 2 * hb {
            return Err(bad(
                "heartbeat_timeout_ms",
                format!(
                    "must be at least twice the heartbeat period ({} ms)",
                    2 * hb.as_millis()
                ),
            ));
        }
        // At most 2 s: a command attached to the deployment takes a status silent for
        // `watch::STATUS_SILENT` (5 s) as a dead supervisor.
        if !(Duration::from_millis(50)..=Duration::from_millis(2000)).contains(&self.status_period)
        {
            return Err(bad(
                "status_period_ms",
                format!(
                    "{} is not between 50 and 2000",
                    self.status_period.as_millis()
                ),
            ));
        }
        self.restart
            .validate()
            .map_err(|(f, why)| bad(format!("restart.{f}"), why))?;
        let mut total = 0u32;
        for g in &self.children {
            let name = kind_name(g.kind);
            let field = |f: &str| format!("children.{name}.{f}");
            if g.binary.trim().is_empty() {
                return Err(bad(field("binary"), "must not be empty"));
            }
            let max = match g.kind {
                ProcessKind::Simulator => MAX_CHILDREN as u32,
                // workers sharded by task id, each a server of `recognize`
                ProcessKind::Recognizer => gdgr_msg::qos::MAX_RECOGNIZER_WORKERS as u32,
                _ => 1,
            };
            if g.count > max {
                return Err(bad(
                    field("count"),
                    format!("{} is more than {max}", g.count),
                ));
            }
            if g.finish && !g.enabled {
                return Err(bad(
                    field("finish"),
                    "a disabled kind cannot finish the deployment (enable it or set finish = false)",
                ));
            }
            if g.finish && g.count != 1 {
                return Err(bad(
                    field("finish"),
                    format!(
                        "only a kind with count = 1 can finish the deployment (count is {})",
                        g.count
                    ),
                ));
            }
            for a in &g.args {
                let flag = a.split('=').next().unwrap_or(a);
                if MANAGED_FLAGS.contains(&flag)
                    || (g.kind == ProcessKind::Recognizer && flag == WORKERS_FLAG)
                {
                    return Err(bad(
                        field("args"),
                        format!("{a:?}: the supervisor passes {flag} itself"),
                    ));
                }
            }
            if g.enabled {
                total += g.count;
            }
        }
        if total as usize > MAX_CHILDREN {
            return Err(bad(
                "children",
                format!("{total} processes in all; at most {MAX_CHILDREN}"),
            ));
        }
        Ok(())
    }

    /// The log directory as a path to use (`log_dir` under `state_dir` unless absolute).
    pub fn log_dir_path(&self) -> PathBuf {
        self.state_dir.join(&self.log_dir)
    }

    /// The supervisor's log file path.
    pub fn log_file_path(&self) -> PathBuf {
        self.log_dir_path().join(&self.log_file)
    }

    /// The group of `kind` (every kind of [`START_ORDER`] has one).
    pub fn group_mut(&mut self, kind: ProcessKind) -> &mut ChildGroup {
        self.children
            .iter_mut()
            .find(|g| g.kind == kind)
            .expect("every START_ORDER kind has a group")
    }

    /// Every child to run, in start order.
    pub fn child_specs(&self) -> Vec<ChildSpec> {
        let mut out = Vec::new();
        for kind in START_ORDER {
            for g in self.children.iter().filter(|g| g.kind == kind && g.enabled) {
                let mut args = g.args.clone();
                if kind == ProcessKind::Recognizer && g.count > 1 {
                    args.extend([WORKERS_FLAG.to_string(), g.count.to_string()]);
                }
                for instance in 0..g.count {
                    out.push(ChildSpec {
                        kind,
                        instance,
                        binary: g.binary.clone(),
                        args: args.clone(),
                        finish: g.finish,
                    });
                }
            }
        }
        out
    }

    /// Whether some child's clean exit ends the deployment (a job rather than a service).
    pub fn is_job(&self) -> bool {
        self.children.iter().any(|g| g.enabled && g.finish)
    }

    /// The deployment as a TOML file the supervisor reads back as `self` (every field written;
    /// durations in whole milliseconds, the restart window in whole seconds). Fails on a path
    /// that is not UTF-8 (TOML strings are).
    pub fn to_toml(&self) -> Result<String, DeploymentError> {
        let ms = |d: Duration| Some(d.as_millis() as u64);
        let raw = RawDeployment {
            prefix: Some(self.prefix.clone()),
            state_dir: Some(self.state_dir.clone()),
            log_dir: Some(self.log_dir.clone()),
            log_file: Some(self.log_file.clone()),
            log_level: Some(self.log_level.clone()),
            bin_dir: Some(self.bin_dir.clone().unwrap_or_default()),
            heartbeat_timeout_ms: ms(self.heartbeat_timeout),
            drain_timeout_ms: ms(self.drain_timeout),
            status_period_ms: ms(self.status_period),
            restart: Some(RawRestart {
                backoff_initial_ms: ms(self.restart.initial),
                backoff_max_ms: ms(self.restart.max),
                backoff_multiplier: Some(self.restart.multiplier),
                limit: Some(self.restart.limit),
                window_secs: Some(self.restart.window.as_secs()),
            }),
            children: Some(
                self.children
                    .iter()
                    .map(|g| {
                        let raw = RawChild {
                            enabled: Some(g.enabled),
                            binary: Some(g.binary.clone()),
                            count: Some(g.count),
                            args: Some(g.args.clone()),
                            finish: Some(g.finish),
                        };
                        (kind_name(g.kind).to_string(), raw)
                    })
                    .collect(),
            ),
        };
        toml::to_string(&raw).map_err(|e| bad("deployment", format!("not writable as TOML: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = include_str!("../../../config/default.toml");

    #[test]
    fn the_file_equals_the_embedded_defaults() {
        assert_eq!(
            Deployment::from_toml_str(FILE).unwrap(),
            Deployment::default()
        );
        assert_eq!(
            Deployment::from_toml_str("").unwrap(),
            Deployment::default()
        );
        Deployment::default().validate().unwrap();
    }

    #[test]
    fn every_field_of_the_file_is_read() {
        // Change each value of the file and check the parsed config changes, or is refused with
        // that very field named (finish = true on a kind of count 2): no field is ignored.
        let mut seen = 0;
        let mut table = String::new();
        for (i, line) in FILE.lines().enumerate() {
            if let Some(t) = line.strip_prefix('[') {
                table = format!("{}.", t.trim_end_matches(']'));
            }
            let Some((key, value)) = line.split_once(" = ") else {
                continue;
            };
            if line.starts_with('#') {
                continue;
            }
            let new = match value {
                "true" => "false".to_string(),
                "false" => "true".to_string(),
                "[]" => "[\"--x\"]".to_string(),
                "\"\"" => "\"/opt/x\"".to_string(),
                v if v.starts_with('"') => format!("\"{}x\"", v.trim_matches('"')),
                "2.0" => "3.0".to_string(),
                v => format!("{}", v.parse::<u64>().unwrap() - 1),
            };
            let mut lines: Vec<String> = FILE.lines().map(String::from).collect();
            lines[i] = format!("{key} = {new}");
            match Deployment::from_toml_str(&lines.join("\n")) {
                Ok(changed) => assert_ne!(
                    changed,
                    Deployment::default(),
                    "line {} is ignored: {line}",
                    i + 1
                ),
                Err(e) => assert_eq!(e.what, format!("{table}{key}"), "line {}: {line}", i + 1),
            }
            seen += 1;
        }
        assert!(seen >= 29, "only {seen} fields found");
    }

    #[test]
    fn bad_values_name_the_field() {
        let e = |t: &str| Deployment::from_toml_str(t).unwrap_err().what;
        assert_eq!(e("prefix = \"a/b\""), "prefix");
        assert_eq!(e("heartbeat_timeout_ms = 100"), "heartbeat_timeout_ms");
        assert_eq!(
            e("[restart]\nbackoff_multiplier = 0.5"),
            "restart.backoff_multiplier"
        );
        assert_eq!(
            e("[restart]\nbackoff_multiplier = nan"),
            "restart.backoff_multiplier"
        );
        assert_eq!(e("[restart]\nlimit = 0"), "restart.limit");
        assert_eq!(e("[children.adapter]\ncount = 2"), "children.adapter.count");
        assert_eq!(
            e("[children.simulator]\ncount = 17"),
            "children.simulator.count"
        );
        assert_eq!(
            e("[children.learner]\nargs = [\"--state=x\"]"),
            "children.learner.args"
        );
        assert_eq!(
            e("[children.learner]\nbinary = \"\""),
            "children.learner.binary"
        );
        assert_eq!(e("[children.robot]\ncount = 1"), "[children.robot]");
        assert_eq!(
            e("[children.simulator]\nfinish = true"),
            "children.simulator.finish"
        );
        assert_eq!(
            e("[children.learner]\nfinish = true\nenabled = false"),
            "children.learner.finish"
        );
        assert_eq!(e("colour = 1"), "line 1, column 1");
        assert_eq!(e("[children.learner]\ncolor = 1"), "line 2, column 1");
        assert_eq!(e("log_level = \"verbose!!\""), "log_level");
    }

    #[test]
    fn syntax_and_type_errors_give_file_line_and_column() {
        let dir = std::env::temp_dir().join(format!("gdgr-deploy-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("bad.toml");
        std::fs::write(&f, "prefix = \"x\"\nlog_level = info\n").unwrap();
        let e = Deployment::load(&f).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}: line 2, column 13: ", f.display())),
            "{e}"
        );
        std::fs::write(&f, "[restart]\n  limit = \"five\"\n").unwrap();
        let e = Deployment::load(&f).unwrap_err().to_string();
        assert!(e.contains("line 2, column 11: invalid type"), "{e}");
        assert!(!e.contains("byte"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn specs_follow_the_start_order_and_skip_disabled_kinds() {
        let c = Deployment::from_toml_str(
            "[children.learner]\nenabled = false\n[children.simulator]\ncount = 3\nargs = [\"--worlds\", \"8\"]",
        )
        .unwrap();
        let specs: Vec<_> = c
            .child_specs()
            .into_iter()
            .map(|s| (s.kind, s.instance))
            .collect();
        assert_eq!(
            specs,
            vec![
                (ProcessKind::Adapter, 0),
                (ProcessKind::Simulator, 0),
                (ProcessKind::Simulator, 1),
                (ProcessKind::Simulator, 2),
                (ProcessKind::Recognizer, 0),
            ]
        );
        assert_eq!(c.child_specs()[1].args, vec!["--worlds", "8"]);
        assert!(
            c.child_specs()[4].args.is_empty(),
            "one recognizer: no --workers"
        );
        assert!(!c.is_job());
        assert_eq!(
            c.log_file_path(),
            PathBuf::from("gdgr-state/logs/supervisor.log")
        );
        let abs = Deployment::from_toml_str("log_dir = \"/var/log/gdgr\"").unwrap();
        assert_eq!(
            abs.log_file_path(),
            PathBuf::from("/var/log/gdgr/supervisor.log")
        );
    }

    #[test]
    fn recognizer_workers_are_told_how_many_they_are() {
        let c = Deployment::from_toml_str(
            "[children.recognizer]\ncount = 3\nargs = [\"--spin-micros\", \"0\"]",
        )
        .unwrap();
        let workers: Vec<_> = c
            .child_specs()
            .into_iter()
            .filter(|s| s.kind == ProcessKind::Recognizer)
            .map(|s| (s.instance, s.args))
            .collect();
        let args = |_| {
            vec![
                "--spin-micros".to_string(),
                "0".into(),
                "--workers".into(),
                "3".into(),
            ]
        };
        assert_eq!(workers, (0..3).map(|i| (i, args(i))).collect::<Vec<_>>());
        let e = |t: &str| Deployment::from_toml_str(t).unwrap_err().what;
        assert_eq!(
            e("[children.recognizer]\ncount = 9"),
            "children.recognizer.count"
        );
        assert_eq!(
            e("[children.recognizer]\ncount = 2\nargs = [\"--workers\", \"2\"]"),
            "children.recognizer.args"
        );
    }

    #[test]
    fn a_written_deployment_reads_back_as_itself() {
        let d = Deployment::default();
        assert_eq!(Deployment::from_toml_str(&d.to_toml().unwrap()).unwrap(), d);
        // A training deployment as `gdgr train` builds one: every kind of field changed.
        let mut t = Deployment {
            prefix: "train-1".into(),
            state_dir: "/tmp/run \"x\"".into(),
            bin_dir: Some("/opt/gdgr/bin".into()),
            drain_timeout: Duration::from_secs(60),
            ..Deployment::default()
        };
        t.restart.multiplier = 1.5;
        t.group_mut(ProcessKind::Adapter).enabled = false;
        t.group_mut(ProcessKind::Simulator).count = 3;
        let learner = t.group_mut(ProcessKind::Learner);
        learner.finish = true;
        learner.args = vec![
            "--run".into(),
            "runs/a b".into(),
            "--set".into(),
            "x=[1, 2]".into(),
        ];
        t.validate().unwrap();
        assert!(t.is_job());
        let text = t.to_toml().unwrap();
        assert_eq!(Deployment::from_toml_str(&text).unwrap(), t, "{text}");
    }
}
