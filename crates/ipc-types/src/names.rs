//! Service names under the run's prefix.

use crate::Process;

/// The prefix of a run: `[A-Za-z0-9_-]`, 1 to 24 characters; also iceoryx2's `global.prefix`.
/// (iceoryx2 names its event sockets after the prefix under the run's directory, which also bears the
/// prefix, and a unix socket path holds at most 107 bytes.)
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunPrefix(String);

impl RunPrefix {
    pub fn new(s: &str) -> Result<RunPrefix, String> {
        if s.is_empty() || s.len() > 24 {
            return Err(format!("prefix '{s}' must have 1 to 24 characters"));
        }
        if !s
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            return Err(format!(
                "prefix '{s}' may only hold A-Z, a-z, 0-9, '_' and '-'"
            ));
        }
        Ok(RunPrefix(s.to_string()))
    }
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Plant state, published every period (publish-subscribe, and an event of the same name that
    /// wakes the controller).
    pub fn plant_state(&self) -> String {
        format!("{}/plant/state", self.0)
    }
    /// Controller command, one per plant state.
    pub fn control_command(&self) -> String {
        format!("{}/controller/command", self.0)
    }
    /// Newest impedance profile from the estimator (last value wins).
    pub fn impedance_profile(&self) -> String {
        format!("{}/estimator/impedance", self.0)
    }
    /// Supervisor's mode and heartbeat to every child.
    pub fn supervisor_command(&self) -> String {
        format!("{}/supervisor/command", self.0)
    }
    /// A child's heartbeat to the supervisor.
    pub fn heartbeat(&self, p: Process) -> String {
        format!("{}/heartbeat/{}", self.0, p.name())
    }
}

impl std::fmt::Display for RunPrefix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
