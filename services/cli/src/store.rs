//! `gdgr store ...`: look into, check and migrate the information-state store.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use gdgr_store::Store;

#[derive(Subcommand, Debug)]
pub enum StoreCommand {
    /// List what the store holds: domains, GC policy versions with their evaluation, cached goal
    /// evaluations, goal policies, the last tasks.
    Inspect(InspectArgs),
    /// Decode every record of every tree; report undecodable records (tree and key) and broken
    /// references. Writes nothing. Exit code 1 when the store is damaged.
    Check(StateArg),
    /// Upgrade a store of an older schema version to this build's version, one transaction per
    /// step. Refuses stores from a newer gdgr.
    Migrate(StateArg),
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
    }
}
