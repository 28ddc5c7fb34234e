//! The gdgr supervisor: starts every service process of one deployment, watches them and stops
//! them in order.
//!
//! * the deployment file (`config/default.toml`) and the restart policy are
//!   [`gdgr_service::deployment`] and [`gdgr_service::restart`] (`gdgr train` writes one too);
//! * [`table`]: the children as a state machine, testable without processes;
//! * [`lock`]: one supervisor per prefix and per store;
//! * [`supervise`]: the tokio side that spawns, reaps, kills and publishes (the binary's body).
//!
//! **Architecture invariant:** knows processes, not the domain: it never opens the store or
//! speaks any service other than `heartbeat` and `status`.

pub mod lock;
pub mod supervise;
pub mod table;
