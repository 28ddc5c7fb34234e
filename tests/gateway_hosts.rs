//! The hosts of the gateway tests (`#[path]`-included by each): two iceoryx2 domains (their
//! own config root and prefix, from `config/iceoryx2.toml` in each host's working directory)
//! and, when `ip netns add` works here (root), two network namespaces joined by a veth pair.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use gdgr_tests::{ChildGuard, parse_counts, release_bin, repo_root, unique_prefix};

pub const T: Duration = Duration::from_secs(30);

/// Two network namespaces joined by a veth pair, deleted on drop.
pub struct Netns {
    pub a: String,
    pub b: String,
    pub addr_a: String,
}

impl Netns {
    fn ip(args: &[&str]) -> Result<()> {
        let out = Command::new("ip")
            .args(args)
            .output()
            .context("running ip")?;
        ensure!(
            out.status.success(),
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        );
        Ok(())
    }

    /// None when network namespaces cannot be made here (not root, no `ip`, a container).
    pub fn try_new() -> Option<Self> {
        let id = std::process::id() % 100_000;
        let n = Netns {
            a: format!("gdgr-gwA-{id}"),
            b: format!("gdgr-gwB-{id}"),
            addr_a: "10.213.7.1".into(),
        };
        if Self::ip(&["netns", "add", &n.a]).is_err() {
            return None;
        }
        let (va, vb) = (format!("gwa{id}"), format!("gwb{id}"));
        let made = (|| -> Result<()> {
            Self::ip(&["netns", "add", &n.b])?;
            Self::ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
            Self::ip(&["link", "set", &va, "netns", &n.a])?;
            Self::ip(&["link", "set", &vb, "netns", &n.b])?;
            for (ns, dev, addr) in [(&n.a, &va, "10.213.7.1/24"), (&n.b, &vb, "10.213.7.2/24")] {
                Self::ip(&["-n", ns, "addr", "add", addr, "dev", dev])?;
                Self::ip(&["-n", ns, "link", "set", dev, "up"])?;
                Self::ip(&["-n", ns, "link", "set", "lo", "up"])?;
            }
            Ok(())
        })();
        match made {
            Ok(()) => Some(n),
            Err(e) => {
                eprintln!("network namespaces unavailable ({e:#}); the hosts share loopback");
                drop(n);
                None
            }
        }
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // deleting a namespace deletes its end of the veth pair, and with it the pair
        let _ = Self::ip(&["netns", "del", &self.a]);
        let _ = Self::ip(&["netns", "del", &self.b]);
    }
}

/// One host: its working directory (with `config/iceoryx2.toml`: its own iceoryx2 domain), its
/// instance prefix and, if any, its network namespace.
pub struct Host {
    pub dir: PathBuf,
    pub prefix: String,
    pub netns: Option<String>,
    /// The iceoryx2 file prefix of this host's domain (its shared memory in /dev/shm).
    iox2_prefix: String,
}

impl Host {
    pub fn new(root: &Path, name: &str, netns: Option<String>) -> Result<Self> {
        let dir = root.join(name);
        std::fs::create_dir_all(dir.join("config"))?;
        std::fs::create_dir_all(dir.join("state"))?;
        let iox2_prefix = format!("iox2gw{}{name}_", std::process::id() % 100_000);
        std::fs::write(
            dir.join("config/iceoryx2.toml"),
            format!(
                "[global]\nroot-path = \"{}/\"\nprefix = \"{iox2_prefix}\"\n",
                dir.join("iox2").display()
            ),
        )?;
        Ok(Self {
            dir,
            prefix: unique_prefix(&format!("gw{name}")),
            netns,
            iox2_prefix,
        })
    }

    pub fn command(&self, bin: &Path) -> Command {
        let mut c = match &self.netns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns]).arg(bin);
                c
            }
            None => Command::new(bin),
        };
        c.current_dir(&self.dir);
        c
    }

    pub fn spawn(&self, name: &str, args: &[&str]) -> Result<ChildGuard> {
        let bin = release_bin(name)?;
        ChildGuard::spawn_cmd(self.command(&bin).args(args), &bin)
    }

    pub fn gateway(&self, role: &str, endpoint: (&str, &str), key: &str) -> Result<ChildGuard> {
        let config = repo_root().join("config/gateway.toml");
        let gw = self.spawn(
            "gdgr-gateway",
            &[
                "--log",
                "warn",
                "--prefix",
                &self.prefix,
                "--role",
                role,
                "--gateway-config",
                config.to_str().unwrap(),
                endpoint.0,
                endpoint.1,
                "--key-prefix",
                key,
            ],
        )?;
        gw.expect_line("ready", T)
            .context("gateway did not start")?;
        Ok(gw)
    }

    /// `gdgr feed` of the trace on this host's prefix (or `prefix`), as task `task`.
    pub fn feed(
        &self,
        prefix: &str,
        task: u64,
        trace: &Path,
        timeout: &str,
    ) -> Result<(bool, String)> {
        let out = self
            .command(&release_bin("gdgr")?)
            .args(["feed", "--prefix", prefix, "--task", &task.to_string()])
            .args([
                "--goal-cells",
                "4x4,7x3,3x7",
                "--timeout",
                timeout,
                "--observations",
            ])
            .arg(trace)
            .output()?;
        Ok(gdgr_tests::success_and_text(&out))
    }
}

impl Drop for Host {
    /// Removes the domain's shared memory (declare a host before the processes it runs, so they
    /// are stopped first).
    fn drop(&mut self) {
        if let Ok(dir) = std::fs::read_dir("/dev/shm") {
            for e in dir.flatten() {
                if e.file_name()
                    .to_string_lossy()
                    .starts_with(&self.iox2_prefix)
                {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }
}

/// SIGTERM to a gateway, then its `bye` counters.
pub fn bye(gw: &ChildGuard) -> Result<std::collections::BTreeMap<String, u64>> {
    gdgr_tests::send_signal(gw.id(), libc::SIGTERM)?;
    let line = gw.expect_line("bye", T)?;
    parse_counts(&line)
}

/// Two hosts A and B under `root`, in network namespaces when possible, and the zenoh endpoint
/// the hub on A listens on.
pub fn two_hosts(root: &Path, port_salt: u32) -> Result<(Option<Netns>, Host, Host, String)> {
    let netns = Netns::try_new();
    eprintln!(
        "hosts: {}",
        if netns.is_some() {
            "two network namespaces joined by veth, two iceoryx2 domains"
        } else {
            "two iceoryx2 domains on loopback (no network namespaces here)"
        }
    );
    let a = Host::new(root, "A", netns.as_ref().map(|n| n.a.clone()))?;
    let b = Host::new(root, "B", netns.as_ref().map(|n| n.b.clone()))?;
    let port = 20_000 + (std::process::id() + port_salt) % 20_000;
    let addr = match &netns {
        Some(n) => format!("tcp/{}:{port}", n.addr_a),
        None => format!("tcp/127.0.0.1:{port}"),
    };
    Ok((netns, a, b, addr))
}
