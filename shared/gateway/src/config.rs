//! The gateway's configuration: `config/gateway.toml` (every key documented there), one table
//! per role (`[roles.hub]`, `[roles.edge]`) over the shared keys at the top.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use gdgr_core::toml_file::{self, TomlError};
use gdgr_msg::carry::{Carried, Pattern};

use crate::shard::{MAX_SHARDS, ShardSpec};
use serde::Deserialize;

/// The file the service reads when given none.
pub const DEFAULT_CONFIG_PATH: &str = "config/gateway.toml";

/// Which way a carried service crosses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Local to the network: the samples of local publishers are put on zenoh; the requests of
    /// local clients are sent as zenoh queries (the gateway is a local server).
    Out,
    /// The network to local: zenoh samples are published locally; zenoh queries are sent to
    /// the local servers (the gateway is a local client).
    In,
}

/// One carried service and its direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Route {
    pub carried: Carried,
    pub direction: Direction,
}

/// A resolved gateway configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct GatewayConfig {
    /// zenoh keys are `<key_prefix>/<service path>` (`gdgr/feed/17`).
    pub key_prefix: String,
    /// zenoh mode: `peer` or `client` (a `client` needs a router).
    pub mode: String,
    /// zenoh endpoints this gateway listens on (`tcp/127.0.0.1:7447`); empty: none.
    pub listen: Vec<String>,
    /// zenoh endpoints this gateway connects to (retried until they answer).
    pub connect: Vec<String>,
    /// A zenoh JSON5 configuration file applied first (TLS, user/password, access control).
    pub zenoh_config: Option<PathBuf>,
    pub routes: Vec<Route>,
    /// How long a forwarded request waits for its response.
    pub query_timeout: Duration,
    /// How often the local service list is read for new per-task services.
    pub discovery_period: Duration,
    /// A carried per-task service silent this long is closed (reopened when it speaks again).
    pub idle_close: Duration,
    /// After a sample, poll this long before sleeping on the services' events.
    pub spin: Duration,
    /// zenoh express: every sample is sent at once instead of batched with the next ones.
    pub express: bool,
    /// A recognizer shard: this gateway answers `recognize` for shard `i` of `n` and carries in
    /// only the feeds of the tasks it was asked for (`shard = "i/n"`; [`crate::shard`]).
    pub shard: Option<ShardSpec>,
    /// A routing gateway: `recognize` goes to one of this many shards by task id, and a lost
    /// shard's unsettled tasks are taken over (`shards = n`; [`crate::shard`]).
    pub shards: Option<u32>,
    /// The feed observations a routing gateway keeps per followed task for a take-over.
    pub replay_limit: usize,
}

impl Default for GatewayConfig {
    fn default() -> Self {
        Self {
            key_prefix: "gdgr".into(),
            mode: "peer".into(),
            listen: Vec::new(),
            connect: Vec::new(),
            zenoh_config: None,
            routes: Vec::new(),
            query_timeout: Duration::from_millis(5000),
            discovery_period: Duration::from_millis(50),
            idle_close: Duration::from_secs(60),
            spin: Duration::from_micros(2000),
            express: false,
            shard: None,
            shards: None,
            replay_limit: 100_000,
        }
    }
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawFile {
    key_prefix: Option<String>,
    mode: Option<String>,
    query_timeout_ms: Option<u64>,
    discovery_ms: Option<u64>,
    idle_close_secs: Option<u64>,
    spin_micros: Option<u64>,
    express: Option<bool>,
    zenoh_config: Option<PathBuf>,
    roles: Option<BTreeMap<String, RawRole>>,
}

#[derive(Deserialize, Default, Clone)]
#[serde(deny_unknown_fields)]
struct RawRole {
    listen: Option<Vec<String>>,
    connect: Option<Vec<String>>,
    zenoh_config: Option<PathBuf>,
    #[serde(rename = "out")]
    outgoing: Option<Vec<String>>,
    #[serde(rename = "in")]
    incoming: Option<Vec<String>>,
    shard: Option<String>,
    shards: Option<u32>,
    replay_limit: Option<usize>,
}

/// A bad configuration: the file, the place and the reason.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error(transparent)]
    Toml(#[from] TomlError),
    #[error("{origin}: no role {role:?} (the file has: {known})")]
    NoRole {
        origin: String,
        role: String,
        known: String,
    },
    #[error("{what}: {why}")]
    Invalid { what: String, why: String },
}

fn invalid(what: impl Into<String>, why: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        what: what.into(),
        why: why.into(),
    }
}

impl GatewayConfig {
    /// Reads role `role` of the file at `path`.
    pub fn load(path: &Path, role: &str) -> Result<Self, ConfigError> {
        let text = toml_file::read(path)?;
        Self::from_toml_str(&text, &path.display().to_string(), role)
    }

    /// Parses role `role` of a TOML document (`origin` names it in errors). Relative
    /// `zenoh_config` paths are taken as they are (relative to the working directory).
    pub fn from_toml_str(text: &str, origin: &str, role: &str) -> Result<Self, ConfigError> {
        let raw: RawFile = toml_file::parse(text, origin)?;
        let roles = raw.roles.unwrap_or_default();
        let Some(r) = roles.get(role).cloned() else {
            return Err(ConfigError::NoRole {
                origin: origin.into(),
                role: role.into(),
                known: if roles.is_empty() {
                    "no [roles.*] table".into()
                } else {
                    roles.keys().cloned().collect::<Vec<_>>().join(", ")
                },
            });
        };
        let mut c = GatewayConfig::default();
        if let Some(v) = raw.key_prefix {
            c.key_prefix = v;
        }
        if let Some(v) = raw.mode {
            c.mode = v;
        }
        if let Some(v) = raw.query_timeout_ms {
            c.query_timeout = Duration::from_millis(v);
        }
        if let Some(v) = raw.discovery_ms {
            c.discovery_period = Duration::from_millis(v);
        }
        if let Some(v) = raw.idle_close_secs {
            c.idle_close = Duration::from_secs(v);
        }
        if let Some(v) = raw.spin_micros {
            c.spin = Duration::from_micros(v);
        }
        if let Some(v) = raw.express {
            c.express = v;
        }
        c.zenoh_config = r.zenoh_config.or(raw.zenoh_config);
        if let Some(v) = &r.shard {
            c.shard = Some(ShardSpec::parse(v).map_err(|why| {
                ConfigError::from(toml_file::invalid(
                    text,
                    origin,
                    &["roles", role, "shard"],
                    format!("roles.{role}.shard: {why}"),
                ))
            })?);
        }
        c.shards = r.shards;
        if let Some(v) = r.replay_limit {
            c.replay_limit = v;
        }
        c.listen = r.listen.unwrap_or_default();
        c.connect = r.connect.unwrap_or_default();
        let table = format!("roles.{role}");
        for (list, direction, key) in [
            (r.outgoing.unwrap_or_default(), Direction::Out, "out"),
            (r.incoming.unwrap_or_default(), Direction::In, "in"),
        ] {
            for name in list {
                let carried = Carried::from_config_name(&name).ok_or_else(|| {
                    let known: Vec<&str> = Carried::ALL.iter().map(|c| c.config_name()).collect();
                    let hint = toml_file::closest(&name, &known)
                        .map(|k| format!(" (did you mean {k:?}?)"))
                        .unwrap_or_default();
                    ConfigError::from(toml_file::invalid(
                        text,
                        origin,
                        &["roles", role, key],
                        format!(
                            "{table}.{key}: {name:?} is not a service a gateway carries{hint}; known: {}",
                            known.join(", ")
                        ),
                    ))
                })?;
                c.routes.push(Route { carried, direction });
            }
        }
        c.validate().map_err(|e| match e {
            ConfigError::Invalid { what, why } => ConfigError::from(toml_file::error_at(
                text,
                origin,
                None,
                format!("{what}: {why}"),
            )),
            e => e,
        })?;
        Ok(c)
    }

    /// Checks every field; the error names it.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let k = &self.key_prefix;
        if k.is_empty()
            || k.starts_with('/')
            || k.ends_with('/')
            || k.contains("//")
            || k.contains(['*', '$', '?', '#', ' '])
        {
            return Err(invalid(
                "key_prefix",
                format!(
                    "{k:?} is not a zenoh key without wildcards (e.g. \"gdgr\" or \"lab/gdgr\")"
                ),
            ));
        }
        if !matches!(self.mode.as_str(), "peer" | "client") {
            return Err(invalid(
                "mode",
                format!("{:?}: must be \"peer\" or \"client\"", self.mode),
            ));
        }
        for e in self.listen.iter().chain(&self.connect) {
            if !e.contains('/') {
                return Err(invalid(
                    "listen/connect",
                    format!(
                        "{e:?} is not a zenoh endpoint (<proto>/<address>, e.g. tcp/127.0.0.1:7447)"
                    ),
                ));
            }
        }
        for (i, r) in self.routes.iter().enumerate() {
            if let Some(o) = self.routes[..i].iter().find(|o| o.carried == r.carried) {
                return Err(invalid(
                    "out/in",
                    if o.direction == r.direction {
                        format!("{} is listed twice", r.carried.config_name())
                    } else {
                        format!(
                            "{} is listed both out and in (a gateway would echo it back)",
                            r.carried.config_name()
                        )
                    },
                ));
            }
        }
        let has = |c: Carried, d: Direction| {
            self.routes
                .iter()
                .any(|r| r.carried == c && r.direction == d)
        };
        if let Some(s) = self.shard {
            if self.shards.is_some() {
                return Err(invalid(
                    "shard/shards",
                    "a gateway is a recognizer shard (`shard`) or routes to shards (`shards`), not both",
                ));
            }
            if !has(Carried::Recognize, Direction::In) || !has(Carried::Feed, Direction::In) {
                return Err(invalid(
                    "shard",
                    format!(
                        "shard {s} serves recognition tasks: its role must carry `recognize` and `feed/*` in"
                    ),
                ));
            }
        }
        if let Some(n) = self.shards {
            if n == 0 || n > MAX_SHARDS {
                return Err(invalid("shards", format!("{n}: must be 1 to {MAX_SHARDS}")));
            }
            if !has(Carried::Recognize, Direction::Out) || !has(Carried::Feed, Direction::Out) {
                return Err(invalid(
                    "shards",
                    "a routing gateway sends recognition tasks to the shards: its role must carry `recognize` and `feed/*` out",
                ));
            }
            if self.replay_limit == 0 {
                return Err(invalid("replay_limit", "must be more than 0"));
            }
        }
        if self.query_timeout.is_zero() || self.discovery_period.is_zero() {
            return Err(invalid(
                "query_timeout_ms/discovery_ms",
                "must be more than 0",
            ));
        }
        Ok(())
    }

    /// The carried services of one pattern and direction.
    pub fn routes_of(&self, pattern: Pattern, direction: Direction) -> Vec<Carried> {
        self.routes
            .iter()
            .filter(|r| r.direction == direction && r.carried.pattern() == pattern)
            .map(|r| r.carried)
            .collect()
    }

    /// The zenoh key of a service path.
    pub fn key(&self, path: &str) -> String {
        format!("{}/{path}", self.key_prefix)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = r#"
key_prefix = "lab"
[roles.hub]
listen = ["tcp/127.0.0.1:7447"]
in = ["feed/*", "recognize"]
out = ["posterior/*"]
[roles.edge]
connect = ["tcp/127.0.0.1:7447"]
out = ["feed/*", "recognize"]
in = ["posterior/*"]
"#;

    #[test]
    fn roles_resolve() {
        let hub = GatewayConfig::from_toml_str(FILE, "f.toml", "hub").unwrap();
        assert_eq!(hub.key_prefix, "lab");
        assert_eq!(hub.listen, ["tcp/127.0.0.1:7447"]);
        assert!(hub.connect.is_empty());
        assert_eq!(
            hub.routes_of(Pattern::PublishSubscribe, Direction::In),
            [Carried::Feed]
        );
        assert_eq!(
            hub.routes_of(Pattern::RequestResponse, Direction::In),
            [Carried::Recognize]
        );
        assert_eq!(hub.key("feed/3"), "lab/feed/3");
        let edge = GatewayConfig::from_toml_str(FILE, "f.toml", "edge").unwrap();
        assert_eq!(
            edge.routes_of(Pattern::PublishSubscribe, Direction::Out),
            [Carried::Feed]
        );
    }

    #[test]
    fn the_shard_roles_of_the_shipped_file_resolve_and_bad_shard_keys_say_why() {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/gateway.toml"),
        )
        .unwrap();
        let r = GatewayConfig::from_toml_str(&text, "gateway.toml", "shard-router").unwrap();
        assert_eq!(
            (r.shards, r.shard, r.replay_limit),
            (Some(2), None, 100_000)
        );
        for (role, index) in [("shard-0", 0), ("shard-1", 1)] {
            let s = GatewayConfig::from_toml_str(&text, "gateway.toml", role).unwrap();
            assert_eq!(s.shard, Some(ShardSpec { index, count: 2 }), "{role}");
            assert_eq!(s.shards, None);
        }
        let hub = GatewayConfig::from_toml_str(&text, "gateway.toml", "hub").unwrap();
        assert_eq!((hub.shard, hub.shards), (None, None));
        let bad = "[roles.s]\nshard = \"2/2\"\nin = [\"feed/*\", \"recognize\"]\n";
        let e = GatewayConfig::from_toml_str(bad, "f.toml", "s")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("f.toml: line 2") && e.contains("\"2/2\" is not a shard"),
            "{e}"
        );
        let no_in = "[roles.s]\nshard = \"1/2\"\nout = [\"posterior/*\"]\n";
        let e = GatewayConfig::from_toml_str(no_in, "f.toml", "s")
            .unwrap_err()
            .to_string();
        assert!(e.contains("must carry `recognize` and `feed/*` in"), "{e}");
        let router = "[roles.r]\nshards = 2\nin = [\"recognize\"]\n";
        let e = GatewayConfig::from_toml_str(router, "f.toml", "r")
            .unwrap_err()
            .to_string();
        assert!(e.contains("must carry `recognize` and `feed/*` out"), "{e}");
        let zero = "[roles.r]\nshards = 0\nout = [\"recognize\", \"feed/*\"]\n";
        let e = GatewayConfig::from_toml_str(zero, "f.toml", "r")
            .unwrap_err()
            .to_string();
        assert!(e.contains("shards: 0: must be 1 to 64"), "{e}");
    }

    #[test]
    fn bad_files_say_where_and_why() {
        let e = GatewayConfig::from_toml_str(FILE, "f.toml", "nope").unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.toml: no role \"nope\" (the file has: edge, hub)"
        );
        let bad = FILE.replace("in = [\"feed/*\", \"recognize\"]", "in = [\"feeds/*\"]");
        let e = GatewayConfig::from_toml_str(&bad, "f.toml", "hub").unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("f.toml: line 5"), "{s}");
        assert!(
            s.contains("\"feeds/*\" is not a service") && s.contains("did you mean \"feed/*\""),
            "{s}"
        );
        let both = FILE.replace("out = [\"posterior/*\"]", "out = [\"feed/*\"]");
        let s = GatewayConfig::from_toml_str(&both, "f.toml", "hub")
            .unwrap_err()
            .to_string();
        assert!(s.contains("feed/* is listed both out and in"), "{s}");
        let s = GatewayConfig::from_toml_str("key_prefix = \"a/*\"\n[roles.x]\n", "f.toml", "x")
            .unwrap_err()
            .to_string();
        assert!(s.contains("key_prefix"), "{s}");
        let s = GatewayConfig::from_toml_str("colour = 1\n", "f.toml", "x")
            .unwrap_err()
            .to_string();
        assert!(s.contains("line 1") && s.contains("colour"), "{s}");
    }
}
