//! The `[fleet]` section's checks: every field another user or a config file can set is hostile
//! input, for its text ends up in Zenoh's keys and endpoints.

use crate::{ConfigError, Fleet};

fn err(field: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError {
        field: field.to_string(),
        reason: reason.into(),
    }
}

/// The most endpoints of each list.
const MAX_ENDPOINTS: usize = 16;

impl Fleet {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let r = &self.robot;
        if !r.is_empty() && !ipc_types::fleet::is_key_safe(r) {
            return Err(err(
                "fleet.robot",
                format!(
                    "must be 1 to 64 of A-Z, a-z, 0-9, '_' and '-' (or empty: the host's name), got {r:?}"
                ),
            ));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return Err(err(
                "fleet.rate_hz",
                format!("must be within (0, 1000] Hz, got {}", self.rate_hz),
            ));
        }
        if !(self.linger_s.is_finite() && (0.0..=600.0).contains(&self.linger_s)) {
            return Err(err(
                "fleet.linger_s",
                format!("must be within 0..=600 s, got {}", self.linger_s),
            ));
        }
        for (field, list) in [
            ("fleet.listen", &self.listen),
            ("fleet.connect", &self.connect),
        ] {
            if list.len() > MAX_ENDPOINTS {
                return Err(err(
                    field,
                    format!("at most {MAX_ENDPOINTS} endpoints, got {}", list.len()),
                ));
            }
            for (i, e) in list.iter().enumerate() {
                check_endpoint(e).map_err(|why| err(&format!("{field}[{i}]"), why))?;
            }
        }
        if let Some(p) = &self.zenoh_config
            && !p.is_absolute()
        {
            return Err(err(
                "fleet.zenoh_config",
                format!("must be an absolute path, got {}", p.display()),
            ));
        }
        Ok(())
    }
}

/// An endpoint is `<protocol>/<address>`, printable ASCII without spaces, at most 256 bytes; Zenoh
/// itself checks the rest when the bridge starts (and the bridge's error names it).
pub fn check_endpoint(e: &str) -> Result<(), String> {
    let Some((proto, addr)) = e.split_once('/') else {
        return Err(format!(
            "{e:?} is not <protocol>/<address> (tcp/127.0.0.1:7447)"
        ));
    };
    if e.len() > 256 || !e.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(format!("{e:?}: at most 256 printable characters, no space"));
    }
    if !matches!(proto, "tcp" | "tls") {
        return Err(format!(
            "{e:?}: protocol {proto:?} is not one this stack's Zenoh has (tcp, tls)"
        ));
    }
    if addr.is_empty() {
        return Err(format!("{e:?}: no address"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hostile_fleet_fields_are_refused_with_their_field() {
        let bad = |f: Fleet| f.validate().unwrap_err().field;
        let mut f = Fleet::default();
        assert!(f.validate().is_ok());
        f.robot = "a/b".into();
        assert_eq!(bad(f.clone()), "fleet.robot");
        f.robot = "r1".into();
        f.rate_hz = f64::NAN;
        assert_eq!(bad(f.clone()), "fleet.rate_hz");
        f.rate_hz = 50.0;
        f.connect = vec!["tcp/127.0.0.1:7447".into(), "udp/1.2.3.4:1".into()];
        assert_eq!(bad(f.clone()), "fleet.connect[1]");
        f.connect = vec!["tcp/a b".into()];
        assert_eq!(bad(f.clone()), "fleet.connect[0]");
        f.connect.clear();
        f.zenoh_config = Some("relative.json5".into());
        assert_eq!(bad(f), "fleet.zenoh_config");
    }

    #[test]
    fn a_host_name_is_made_key_safe() {
        assert_eq!(crate::key_safe("lab.rig/3 a"), "lab-rig-3-a");
        assert_eq!(crate::key_safe(""), "robot");
        let f = Fleet::default();
        let n = f.robot_name();
        assert!(
            !n.is_empty()
                && Fleet {
                    robot: n.clone(),
                    ..f
                }
                .validate()
                .is_ok(),
            "{n}"
        );
    }
}
