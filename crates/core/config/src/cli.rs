//! The command-line arguments every torqueloop binary shares, so that the four processes and
//! the CLI take a configuration the same way: `--config FILE` and `--set SECTION.KEY=VALUE`.

use crate::{Config, ConfigError};
use std::path::PathBuf;

/// `--config FILE` and `--set SECTION.KEY=VALUE` (repeatable), flattened into each binary's
/// arguments.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ConfigArgs {
    /// Configuration file (TOML); the built-in default (SPD+ on the paper's rig) if omitted.
    #[arg(long, short = 'c', value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one key, e.g. `--set controller.kp=[1000,200]` (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub set: Vec<String>,
    /// Run an arm from its URDF instead of the paper's 2-DOF arm (the `[robot]` section's
    /// `urdf`; its gains are tuned by `torqueloop tune`'s rules).
    #[arg(long, value_name = "URDF")]
    pub robot: Option<PathBuf>,
    /// The link the `--robot` chain ends at (`robot.tip`; a branching URDF needs it).
    #[arg(long, value_name = "LINK", requires = "robot")]
    pub tip: Option<String>,
}

impl ConfigArgs {
    /// Loads and validates the configuration.
    pub fn load(&self) -> Result<Config, ConfigError> {
        self.load_with(&[])
    }

    /// Loads and validates the configuration with `extra` overrides after the `--set` ones
    /// (what a binary's own flags, such as `--mode`, set).
    pub fn load_with(&self, extra: &[String]) -> Result<Config, ConfigError> {
        let mut set = self.set.clone();
        set.extend_from_slice(extra);
        let cfg = Config::load_or_builtin(self.config.as_deref(), &set)?;
        match &self.robot {
            Some(urdf) => cfg.with_robot(urdf, self.tip.clone()),
            None => Ok(cfg),
        }
    }
}

/// `key=value` for an override of `key` with a `clap::ValueEnum` value, spelled as the config
/// spells it (the same kebab-case names).
pub fn set_enum(key: &str, value: impl clap::ValueEnum) -> String {
    let name = value
        .to_possible_value()
        .map(|v| v.get_name().to_owned())
        .unwrap_or_default();
    format!("{key}={name}")
}
