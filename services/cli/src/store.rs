//! `gdgr store ...`: look into, check, migrate, back up, restore and repair the information-state
//! store.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use gdgr_store::Store;

#[derive(Subcommand, Debug)]
pub enum StoreCommand {
    /// List what the store holds: domains, GC policy versions with their evaluation, cached goal
    /// evaluations, goal policies, the last tasks.
    Inspect(InspectArgs),
    /// Decode every record of every tree; report undecodable records (tree and key), broken
    /// references and what sled's recovery dropped (compared with the store's ledger: which
    /// tree, how many records, which tasks and policies). Works on a private copy: the store's
    /// directory is never written. Exit code 1 when the store is damaged.
    Check(StateArg),
    /// Upgrade a store of an older schema version to this build's version, one transaction per
    /// step. Refuses stores from a newer gdgr.
    Migrate(StateArg),
    /// Copy the store into DIR (a new or empty folder) and check the copy. Works while a
    /// deployment owns the store: the copy is then taken live and retried until it checks good.
    /// (The adapter also backs the store up by itself every `backup_every_tasks` tasks into
    /// <state>/backups/.)
    Backup(BackupArgs),
    /// Replace the store with the backup in DIR, after checking the backup. Stop the deployment
    /// first. The replaced files are moved to <state>/damaged-<time>/, never deleted; prints
    /// what the backup lacks compared with them.
    Restore(BackupArgs),
    /// Restore the newest backup under <state>/backups/ that checks good and print what it lacks
    /// compared with the damaged store (e.g. "tasks 41..47 are lost"). Stop the deployment first.
    Repair(StateArg),
}

#[derive(Args, Debug)]
pub struct BackupArgs {
    /// The backup folder.
    pub dir: PathBuf,
    #[command(flatten)]
    pub state: StateArg,
}

#[derive(Args, Debug)]
pub struct StateArg {
    /// Store folder (default: $GDGR_STATE, else ./gdgr-state).
    #[arg(long)]
    pub state: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct InspectArgs {
    #[command(flatten)]
    pub state: StateArg,
    /// How many of the last tasks to list.
    #[arg(long, default_value_t = 10)]
    pub tasks: usize,
}

pub fn dispatch(cmd: StoreCommand) -> anyhow::Result<()> {
    match cmd {
        StoreCommand::Inspect(a) => {
            let dir = gdgr_store::state_dir(a.state.state.as_deref());
            if !dir.exists() {
                anyhow::bail!(crate::exit::InputError(format!(
                    "no store at {}: it is created on first use by `gdgr run` (or give --state DIR)",
                    dir.display()
                )));
            }
            let store = Store::open(&dir)?;
            print!("{}", store.inspect_with(a.tasks)?);
            print_learned_agents(&store)?;
            Ok(())
        }
        StoreCommand::Check(a) => {
            let dir = gdgr_store::state_dir(a.state.as_deref());
            let report = Store::check(&dir)?;
            println!("{report}");
            if report.is_ok() {
                Ok(())
            } else {
                anyhow::bail!("the store at {} is damaged (see above)", dir.display())
            }
        }
        StoreCommand::Migrate(a) => {
            let dir = gdgr_store::state_dir(a.state.as_deref());
            let report = Store::migrate(&dir)?;
            println!("{report}");
            Ok(())
        }
        StoreCommand::Backup(a) => {
            let dir = gdgr_store::state_dir(a.state.state.as_deref());
            let r = gdgr_store::backup_dir(&dir, &a.dir)
                .with_context(|| format!("backing up the store at {}", dir.display()))?;
            println!("{r}");
            Ok(())
        }
        StoreCommand::Restore(a) => {
            let dir = gdgr_store::state_dir(a.state.state.as_deref());
            let r = gdgr_store::restore(&a.dir, &dir).with_context(|| {
                format!(
                    "restoring the store at {} from {}",
                    dir.display(),
                    a.dir.display()
                )
            })?;
            println!("{r}");
            Ok(())
        }
        StoreCommand::Repair(a) => {
            let dir = gdgr_store::state_dir(a.state.as_deref());
            let (r, skipped) = gdgr_store::repair(&dir)
                .with_context(|| format!("repairing the store at {}", dir.display()))?;
            for s in skipped {
                println!("skipped backup {s}");
            }
            println!("{r}");
            Ok(())
        }
    }
}

/// What the store has learned of each observed agent, decoded: its fitted model and learned
/// rationality (each used or turned off by its gate), its detour prior and its calibration map.
fn print_learned_agents(store: &Store) -> anyhow::Result<()> {
    let records = store.observers()?;
    if records.is_empty() {
        return Ok(());
    }
    let defaults = gdgr_recognize::marginal::MarginalConfig::default();
    println!(
        "{:<24} {:<26} {:<24} {:<13} calibration (temperature, floor)",
        "observed agent", "fitted model", "learned rationality", "detour prior"
    );
    for r in &records {
        let s = match gdgr_adapt::observers::observer_state(r) {
            Ok(s) => s,
            Err(e) => {
                println!("{:<24} unreadable: {e}", r.agent);
                continue;
            }
        };
        let gate = |open: bool| if open { "used" } else { "off (gate)" };
        let fitted = if s.stats.fit().is_some() {
            gate(s.observer_open())
        } else {
            "not fitted yet"
        };
        let heading = if s.heading_prior(&defaults).is_some() {
            gate(s.heading_open())
        } else {
            "none yet"
        };
        let detour = s
            .subgoal_prior(defaults.subgoal_prior)
            .map_or("-".to_string(), |p| format!("{p:.2}"));
        let calibration = s.tempering().map_or("-".to_string(), |t| {
            format!("{:.2}, {:.3}", t.mean_temperature(), t.mean_floor())
        });
        println!(
            "{:<24} {fitted:<26} {heading:<24} {detour:<13} {calibration}",
            r.agent
        );
    }
    Ok(())
}
