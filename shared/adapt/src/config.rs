//! The `[adapt]` settings (`config/adapt.toml`, embedded as the defaults).

use std::path::Path;

use serde::{Deserialize, Serialize};

use gdgr_core::toml_file::{self, BadValue, TomlError, ensure};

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
    /// DomainAdaptationPhase: goals (free cells) a policy is measured on in a new domain.
    pub domain_eval_goals: u32,
    /// Random starts per evaluation goal in a new domain.
    pub domain_eval_starts: u32,
    /// The best stored policy serves a new domain as it is at this measured success or above.
    pub domain_serve_success: f32,
    /// Below serving, at this success or above it is fine-tuned on the domain (transfer); below
    /// it a policy is trained from scratch.
    pub domain_transfer_success: f32,
    /// Gradient updates of a transfer.
    pub domain_transfer_updates: u64,
    /// Gradient updates of a training from scratch.
    pub domain_scratch_updates: u64,
    pub domain_learning_starts: u64,
    pub domain_num_envs: usize,
    pub domain_buffer_size: usize,
    /// Where a new domain trains in a deployment: `learner` or `adapter`.
    pub domain_trainer: String,
    /// With `domain_trainer = "learner"` and no learner answering: `adapter` or `refuse`.
    pub domain_learner_absent: String,
    /// Seconds the learner has to answer a training request.
    pub domain_learner_wait_s: f32,
    /// Policy folders that are candidates for every new domain besides the stored policies:
    /// each is imported into the store as the policy of its own domain the first time a new
    /// domain is decided (the default: the transferable policy, `policies/transfer`).
    pub domain_candidates: Vec<String>,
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
            domain_eval_goals: 20,
            domain_eval_starts: 5,
            domain_serve_success: 0.9,
            domain_transfer_success: 0.1,
            domain_transfer_updates: 20_000,
            domain_scratch_updates: 60_000,
            domain_learning_starts: 2_000,
            domain_num_envs: 16,
            domain_buffer_size: 300_000,
            domain_trainer: "learner".into(),
            domain_learner_absent: "adapter".into(),
            domain_learner_wait_s: 3.0,
            domain_candidates: vec![gdgr_learn::TRANSFER_POLICY_DIR.to_string()],
        }
    }
}

/// A file's error as the adapter's configuration error (file, line, column and reason).
fn config_error(e: TomlError) -> AdaptError {
    let (origin, reason) = match &e {
        TomlError::Read { path, error } => (path.display().to_string(), error.to_string()),
        TomlError::Content {
            origin,
            place,
            reason,
        } => (
            origin.clone(),
            match place {
                Some(p) => format!("{p}: {reason}"),
                None => reason.clone(),
            },
        ),
    };
    AdaptError::Config { origin, reason }
}

impl AdaptConfig {
    /// The `[adapt]` table of a TOML text (missing: the defaults; unknown fields in it refused);
    /// other tables (other processes' settings, as in a shared `config/default.toml`) are
    /// ignored. Errors name `origin`, the line and the column.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: AdaptConfig = toml_file::parse_table(text, origin, "adapt")
            .map_err(config_error)?
            .unwrap_or_default();
        cfg.check()
            .map_err(|e| config_error(e.in_text(text, origin, &["adapt"])))?;
        Ok(cfg)
    }

    /// Reads `path`'s `[adapt]` table, or the embedded defaults when `path` is `None`. A path
    /// that cannot be read is an error with the OS error.
    pub fn load(path: Option<&Path>) -> Result<Self> {
        match path {
            None => Self::from_toml(DEFAULT_TOML, "embedded config/adapt.toml"),
            Some(p) => {
                let text = toml_file::read(p).map_err(config_error)?;
                Self::from_toml(&text, &p.display().to_string())
            }
        }
    }

    pub fn validate(&self, origin: &str) -> Result<()> {
        self.check().map_err(|e| AdaptError::Config {
            origin: origin.to_string(),
            reason: e.to_string(),
        })
    }

    /// Every range: the [`BadValue`] names the key, the value and what is allowed.
    pub fn check(&self) -> std::result::Result<(), BadValue> {
        ensure(
            self.success_threshold > 0.0 && self.success_threshold <= 1.0,
            "success_threshold",
            self.success_threshold,
            "in (0, 1]",
        )?;
        let count = |key: &str, v: u64| ensure(v >= 1, key, v, "at least 1");
        count("eval_episodes", self.eval_episodes as u64)?;
        count("eval_max_steps", self.eval_max_steps as u64)?;
        ensure(
            self.cache_tolerance_m.is_finite() && self.cache_tolerance_m >= 0.0,
            "cache_tolerance_m",
            self.cache_tolerance_m,
            "a finite number >= 0",
        )?;
        count("fine_tune_updates", self.fine_tune_updates)?;
        count("fine_tune_num_envs", self.fine_tune_num_envs as u64)?;
        count("fine_tune_buffer_size", self.fine_tune_buffer_size as u64)?;
        count("domain_eval_goals", self.domain_eval_goals as u64)?;
        count("domain_eval_starts", self.domain_eval_starts as u64)?;
        for (key, v) in [
            ("domain_serve_success", self.domain_serve_success),
            ("domain_transfer_success", self.domain_transfer_success),
        ] {
            ensure((0.0..=1.0).contains(&v), key, v, "in [0, 1]")?;
        }
        ensure(
            self.domain_transfer_success <= self.domain_serve_success,
            "domain_transfer_success",
            self.domain_transfer_success,
            &format!(
                "at most domain_serve_success ({})",
                self.domain_serve_success
            ),
        )?;
        count("domain_transfer_updates", self.domain_transfer_updates)?;
        count("domain_scratch_updates", self.domain_scratch_updates)?;
        count("domain_num_envs", self.domain_num_envs as u64)?;
        count("domain_buffer_size", self.domain_buffer_size as u64)?;
        ensure(
            ["learner", "adapter"].contains(&self.domain_trainer.as_str()),
            "domain_trainer",
            format!("{:?}", self.domain_trainer),
            "\"learner\" or \"adapter\"",
        )?;
        ensure(
            ["adapter", "refuse"].contains(&self.domain_learner_absent.as_str()),
            "domain_learner_absent",
            format!("{:?}", self.domain_learner_absent),
            "\"adapter\" or \"refuse\"",
        )?;
        ensure(
            self.domain_learner_wait_s.is_finite() && self.domain_learner_wait_s > 0.0,
            "domain_learner_wait_s",
            self.domain_learner_wait_s,
            "a finite number > 0",
        )?;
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

    #[test]
    fn file_errors_name_the_line_column_key_and_range() {
        let e = |t: &str| AdaptConfig::from_toml(t, "a.toml").unwrap_err().to_string();
        assert_eq!(
            e("[adapt]\nseed = 1\nsuccess_threshold = 1.5\n"),
            "adapt config a.toml: line 3, column 1: success_threshold = 1.5: must be in (0, 1]"
        );
        assert_eq!(
            e("[adapt]\neval_episodes = 0\n"),
            "adapt config a.toml: line 2, column 1: eval_episodes = 0: must be at least 1"
        );
        assert_eq!(
            e("[adapt]\nsucess_threshold = 0.5\n"),
            "adapt config a.toml: line 2, column 1: unknown key `sucess_threshold`: did you mean \
             `success_threshold`?"
        );
        assert!(
            e("[adapt]\nseed = \"x\"\n").starts_with("adapt config a.toml: line 2, column 8: "),
            "{}",
            e("[adapt]\nseed = \"x\"\n")
        );
        assert!(e("[adapt]\ncache_tolerance_m = nan\n").contains("cache_tolerance_m = NaN"));
        let missing = AdaptConfig::load(Some(Path::new("/nonexistent/adapt.toml")))
            .unwrap_err()
            .to_string();
        assert!(
            missing.contains("/nonexistent/adapt.toml") && missing.contains("os error 2"),
            "{missing}"
        );
    }
}
