//! The `[adapt]` settings (`config/adapt.toml`, embedded as the defaults).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{AdaptError, Result};

/// The documented settings file, embedded: its values are the defaults.
pub const DEFAULT_TOML: &str = include_str!("../../../config/adapt.toml");

/// Settings of GoalsAdaptationPhase. See `config/adapt.toml` for every field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptConfig {
    pub success_threshold: f32,
    pub eval_episodes: u32,
    pub eval_max_steps: u32,
    pub cache_tolerance_m: f32,
    pub fine_tune_updates: u64,
    pub fine_tune_learning_starts: u64,
    pub fine_tune_num_envs: usize,
    pub fine_tune_buffer_size: usize,
    pub seed: u64,
    /// The adapter backs the store up every this many stored tasks (0: never).
    pub backup_every_tasks: u64,
    /// Backups the adapter keeps under `<state>/backups/` (the oldest are removed).
    pub backup_keep: usize,
}

impl Default for AdaptConfig {
    fn default() -> Self {
        Self {
            success_threshold: 0.9,
            eval_episodes: 20,
            eval_max_steps: 1000,
            cache_tolerance_m: 0.05,
            fine_tune_updates: 3000,
            fine_tune_learning_starts: 512,
            fine_tune_num_envs: 8,
            fine_tune_buffer_size: 100_000,
            seed: 7,
            backup_every_tasks: 10,
            backup_keep: 3,
        }
    }
}

/// A config file: its `[adapt]` table; other tables (other processes' settings, as in a shared
/// `config/default.toml`) are ignored.
#[derive(Deserialize)]
struct File {
    #[serde(default)]
    adapt: AdaptConfig,
}

impl AdaptConfig {
    /// The `[adapt]` table of a TOML text (missing: the defaults; unknown fields in it refused).
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let f: File = toml::from_str(text).map_err(|e| AdaptError::Config {
            origin: origin.to_string(),
            reason: e.to_string(),
        })?;
        f.adapt.validate(origin)?;
        Ok(f.adapt)
    }

    /// Reads `path`'s `[adapt]` table, or the embedded defaults when `path` is `None`.
    pub fn load(path: Option<&Path>) -> Result<Self> {
        match path {
            None => Self::from_toml(DEFAULT_TOML, "embedded config/adapt.toml"),
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| AdaptError::Config {
                    origin: p.display().to_string(),
                    reason: e.to_string(),
                })?;
                Self::from_toml(&text, &p.display().to_string())
            }
        }
    }

    pub fn validate(&self, origin: &str) -> Result<()> {
        let bad = |reason: String| {
            Err(AdaptError::Config {
                origin: origin.to_string(),
                reason,
            })
        };
        if !(self.success_threshold > 0.0 && self.success_threshold <= 1.0) {
            return bad(format!(
                "success_threshold {} must be in (0, 1]",
                self.success_threshold
            ));
        }
        if self.eval_episodes == 0 || self.eval_max_steps == 0 {
            return bad("eval_episodes and eval_max_steps must be at least 1".into());
        }
        if !(self.cache_tolerance_m.is_finite() && self.cache_tolerance_m >= 0.0) {
            return bad(format!(
                "cache_tolerance_m {} must be a finite >= 0",
                self.cache_tolerance_m
            ));
        }
        if self.fine_tune_updates == 0 || self.fine_tune_num_envs == 0 {
            return bad("fine_tune_updates and fine_tune_num_envs must be at least 1".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_file_matches_the_code_defaults() {
        assert_eq!(AdaptConfig::load(None).unwrap(), AdaptConfig::default());
        assert!(AdaptConfig::from_toml("[adapt]\nbogus = 1\n", "t").is_err());
        let other = AdaptConfig::from_toml("[learner]\nx = 1\n[adapt]\nseed = 3\n", "t").unwrap();
        assert_eq!(other.seed, 3);
        assert!(AdaptConfig::from_toml("[adapt]\nsuccess_threshold = 1.5\n", "t").is_err());
    }
}
