//! Service names under the run's prefix.

use crate::Process;

/// The prefix of a run: `[A-Za-z0-9_-]`, 1 to 24 characters; also iceoryx2's `global.prefix`.
/// (iceoryx2 names its event sockets after the prefix under the run's directory, which also bears the
/// prefix, and a unix socket path holds at most 107 bytes.)
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunPrefix(String);

/// A run prefix or a run id that is not one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    #[error("prefix '{0}' must have 1 to 24 characters")]
    PrefixLength(String),
    #[error("prefix '{0}' may only hold A-Z, a-z, 0-9, '_' and '-'")]
    PrefixCharacters(String),
    #[error("run id '{0}' is not <prefix>_<8 hex digits>")]
    RunId(String),
}

impl RunPrefix {
    pub fn new(s: &str) -> Result<RunPrefix, NameError> {
        if s.is_empty() || s.len() > 24 {
            return Err(NameError::PrefixLength(s.to_string()));
        }
        if !s
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            return Err(NameError::PrefixCharacters(s.to_string()));
        }
        Ok(RunPrefix(s.to_string()))
    }
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// One run: the user's prefix and a random nonce, `<prefix>_<8 hex digits>`. It names the run's
/// services and is iceoryx2's `global.prefix` (with a dot), so no other local user can predict the
/// names of a run's shared-memory files and create them first, and a new run never meets the
/// files or processes of an old run of the same prefix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunId {
    prefix: RunPrefix,
    nonce: u32,
    text: String,
}

impl RunId {
    pub fn new(prefix: RunPrefix, nonce: u32) -> RunId {
        let text = format!("{}_{nonce:08x}", prefix.0);
        RunId {
            prefix,
            nonce,
            text,
        }
    }

    /// Parses `<prefix>_<8 hex digits>` (what a child gets as `--run-id`).
    pub fn parse(s: &str) -> Result<RunId, NameError> {
        let bad = || NameError::RunId(s.to_string());
        let (p, n) = s.rsplit_once('_').ok_or_else(bad)?;
        if n.len() != 8
            || !n
                .bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
        {
            return Err(bad());
        }
        let nonce = u32::from_str_radix(n, 16).map_err(|_| bad())?;
        Ok(RunId::new(RunPrefix::new(p)?, nonce))
    }

    pub fn prefix(&self) -> &RunPrefix {
        &self.prefix
    }
    pub fn as_str(&self) -> &str {
        &self.text
    }
    /// The run's private directory name: its nonce (kept short: iceoryx2's unix socket paths hold
    /// the directory and the prefix, at most 107 bytes).
    pub fn dir_name(&self) -> String {
        format!("{:08x}", self.nonce)
    }
    /// iceoryx2's file-name prefix of the run: the run id and a dot.
    pub fn file_prefix(&self) -> String {
        format!("{}.", self.text)
    }
    /// Whether the shared-memory file `name` belongs to this run.
    pub fn owns_file(&self, name: &str) -> bool {
        name.starts_with(&self.file_prefix())
    }
    /// The run id of the shared-memory file `name` when it belongs to a run of `prefix`.
    pub fn of_file(prefix: &RunPrefix, name: &str) -> Option<RunId> {
        let rest = name.strip_prefix(prefix.as_str())?.strip_prefix('_')?;
        let (nonce, _) = rest.split_once('.')?;
        let id = RunId::parse(&format!("{}_{nonce}", prefix.as_str())).ok()?;
        (id.prefix == *prefix).then_some(id)
    }

    /// The name of one of the run's services: `<run id>/<service>`.
    pub fn service(&self, s: Service) -> String {
        format!("{}/{}", self.text, s.path())
    }
    /// Plant state, published every period (publish-subscribe, and an event of the same name that
    /// wakes the controller).
    pub fn plant_state(&self) -> String {
        self.service(Service::PlantState)
    }
    /// Controller command, one per plant state.
    pub fn control_command(&self) -> String {
        self.service(Service::ControlCommand)
    }
    /// Newest impedance profile from the estimator (last value wins).
    pub fn impedance_profile(&self) -> String {
        self.service(Service::ImpedanceProfile)
    }
    /// Supervisor's mode and heartbeat to every child.
    pub fn supervisor_command(&self) -> String {
        self.service(Service::SupervisorCommand)
    }
    /// A child's heartbeat to the supervisor.
    pub fn heartbeat(&self, p: Process) -> String {
        self.service(Service::Heartbeat(p))
    }
    /// The service of this run whose name is `name`, if any (the inverse of [`RunId::service`]).
    pub fn service_named(&self, name: &str) -> Option<Service> {
        Service::all().find(|s| self.service(*s) == name)
    }
}

/// The run's services (each under the run id: [`RunId::service`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Service {
    /// `PlantState`, every plant period; also the event that wakes the controller.
    PlantState,
    /// `ControlCommand`, one per plant state.
    ControlCommand,
    /// `ImpedanceProfile`, newest wins.
    ImpedanceProfile,
    /// `SupervisorCommand`: the supervisor's word and heartbeat.
    SupervisorCommand,
    /// `SupervisorJson`: the supervisor's status, once a second (`report_format::StatusMessage`).
    SupervisorStatus,
    /// `SupervisorJson`: the supervisor's events, as they happen (as the recording's events channel).
    SupervisorEvents,
    /// A child's `Heartbeat`.
    Heartbeat(Process),
}

impl Service {
    /// Every service of a run: the four of the stack, then a heartbeat per process.
    pub fn all() -> impl Iterator<Item = Service> + Clone {
        [
            Service::PlantState,
            Service::ControlCommand,
            Service::ImpedanceProfile,
            Service::SupervisorCommand,
            Service::SupervisorStatus,
            Service::SupervisorEvents,
        ]
        .into_iter()
        .chain(Process::ALL.map(Service::Heartbeat))
    }
    /// The path under the run id.
    pub fn path(self) -> String {
        match self {
            Service::PlantState => "plant/state".into(),
            Service::ControlCommand => "controller/command".into(),
            Service::ImpedanceProfile => "estimator/impedance".into(),
            Service::SupervisorCommand => "supervisor/command".into(),
            Service::SupervisorStatus => "supervisor/status".into(),
            Service::SupervisorEvents => "supervisor/events".into(),
            Service::Heartbeat(p) => format!("heartbeat/{}", p.name()),
        }
    }
}

impl std::fmt::Display for RunId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

impl std::fmt::Display for RunPrefix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(p: &str, n: u32) -> RunId {
        RunId::new(RunPrefix::new(p).unwrap(), n)
    }

    #[test]
    fn every_service_is_found_by_its_name_and_only_in_its_run() {
        let (a, b) = (id("a", 1), id("a", 2));
        assert_eq!(Service::all().count(), 6 + Process::COUNT);
        for s in Service::all() {
            assert_eq!(a.service_named(&a.service(s)), Some(s));
            assert_eq!(b.service_named(&a.service(s)), None);
        }
        assert_eq!(a.service_named("a_00000001/plant/elsewhere"), None);
    }

    #[test]
    fn a_run_id_round_trips_and_names_its_files_only() {
        let a = id("a", 0x1234abcd);
        assert_eq!(a.as_str(), "a_1234abcd");
        assert_eq!(RunId::parse(a.as_str()).unwrap(), a);
        assert!(a.owns_file("a_1234abcd.xyz_node.global_mgmt"));
        assert!(!a.owns_file("a_1234abcde.x"));
        assert_eq!(RunId::of_file(a.prefix(), "a_1234abcd.x"), Some(a.clone()));
        // Runs of the prefix `a_b`, or `a_1234abcd`, are not runs of `a`.
        let pa = RunPrefix::new("a").unwrap();
        assert_eq!(RunId::of_file(&pa, "a_b_1234abcd.x"), None);
        assert_eq!(RunId::of_file(&pa, "a_1234abcd_deadbeef.x"), None);
        assert_eq!(
            RunId::of_file(
                &RunPrefix::new("a_1234abcd").unwrap(),
                "a_1234abcd_deadbeef.x"
            ),
            Some(id("a_1234abcd", 0xdeadbeef))
        );
        for bad in ["a", "a_123", "a_1234ABCD", "_1234abcd", "a_1234abcg"] {
            assert!(RunId::parse(bad).is_err(), "{bad}");
        }
    }
}
