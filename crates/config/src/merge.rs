//! Loading: a preset, a TOML file merged over it, then validation.

use std::path::Path;

use crate::{Config, Preset};

/// A field that holds a value it must not.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid configuration: `{field}`: {reason}")]
pub struct ConfigError {
    /// Dotted path of the field, e.g. `controller.mu`.
    pub field: String,
    pub reason: String,
}

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("config file {path} is not valid TOML for this stack: {message}")]
    Parse { path: String, message: String },
    #[error(transparent)]
    Invalid(#[from] ConfigError),
}

impl Config {
    /// The preset, with the TOML text `overrides` merged over it (tables merge, values replace),
    /// validated.
    pub fn from_preset_and_toml(
        preset: Preset,
        overrides: &str,
        origin: &str,
    ) -> Result<Config, LoadError> {
        let parse_err = |message: String| LoadError::Parse {
            path: origin.to_string(),
            message,
        };
        let over: toml::Table = toml::from_str(overrides).map_err(|e| parse_err(e.to_string()))?;
        // A file may name its own preset; the command line's preset wins only when the file is silent.
        let preset = match over.get("preset").and_then(|v| v.as_str()) {
            Some(p) => p.parse::<Preset>().map_err(|e| parse_err(e.to_string()))?,
            None => preset,
        };
        let mut base: toml::Table =
            toml::from_str(&Config::preset(preset).to_toml()).expect("presets round-trip");
        merge(&mut base, over);
        let cfg: Config = toml::Value::Table(base)
            .try_into()
            .map_err(|e: toml::de::Error| parse_err(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// This config with the TOML text `overrides` merged over it (tables merge, values replace),
    /// validated: a what-if over a recorded run's config.
    pub fn with_overrides(&self, overrides: &str, origin: &str) -> Result<Config, LoadError> {
        let over: toml::Table = toml::from_str(overrides).map_err(|e| LoadError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        let mut base: toml::Table = toml::from_str(&self.to_toml()).expect("configs round-trip");
        merge(&mut base, over);
        let cfg: Config = toml::Value::Table(base)
            .try_into()
            .map_err(|e: toml::de::Error| LoadError::Parse {
                path: origin.to_string(),
                message: e.to_string(),
            })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Load: the preset, the optional file over it, validated.
    pub fn load(preset: Preset, file: Option<&Path>) -> Result<Config, LoadError> {
        match file {
            None => {
                let c = Config::preset(preset);
                c.validate()?;
                Ok(c)
            }
            Some(p) => {
                let text = crate::untrusted::read_text(p, crate::untrusted::CONFIG_LIMIT).map_err(
                    |source| LoadError::Read {
                        path: p.display().to_string(),
                        source,
                    },
                )?;
                Config::from_preset_and_toml(preset, &text, &p.display().to_string())
            }
        }
    }
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}
