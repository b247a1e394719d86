//! A rig config from text, checked section by section with the key named
//! in every error. `rig` and `canopen` hold the types only; the checks
//! that read across sections live here, so that no type's file needs the
//! whole config.

mod canopen;
mod daemon;
mod events;
mod identity;
mod invalid;
mod measurement;
mod plan;
mod safety;
#[cfg(test)]
mod tests;

use crate::config::parse::{ConfigError, parse_toml};
use crate::config::rig::RigConfig;

impl RigConfig {
    /// Parse and validate a config from text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<RigConfig, ConfigError> {
        let config: RigConfig = parse_toml(text, file)?;
        check(&config, file)?;
        Ok(config)
    }
}

/// Every section in turn; the first problem found is the error.
fn check(c: &RigConfig, file: &str) -> Result<(), ConfigError> {
    let ch = invalid::Check { file };
    measurement::check(c, &ch)?;
    events::check(c, &ch)?;
    plan::check(c, &ch)?;
    safety::check(c, &ch)?;
    daemon::check(c, &ch)?;
    identity::check(c, &ch)?;
    canopen::check(c, file)
}
