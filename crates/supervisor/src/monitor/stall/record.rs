//! The report's record of one host stall, classified: what the stall book writes and the report
//! lists (`stalls.records`, `timing` of a safe stop's `stall_before`).

use ipc_types::{Loop, PerLoop};
use serde::{Deserialize, Serialize};

use super::StallKind;

/// One host stall, classified.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StallRecord {
    /// The first late deadline, s after arming, and the stall's length, ms.
    pub at_s: f64,
    pub length_ms: f64,
    /// How late each loop the supervisor sees was (the plant, the estimator, the monitor: the process
    /// table's stall sources), ms (0: on time), as the keys `<loop>_late_ms`.
    #[serde(flatten)]
    pub late_ms: LateMs,
    pub kind: StallKind,
    /// The stalled CPU of a `one-cpu` stall.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// The CPU whose hypervisor steal time grew most over the stall, and by how much, ms.
    pub steal_cpu: Option<usize>,
    pub steal_ms: Option<f64>,
    /// Nothing had tripped when the stall was seen.
    pub while_running: bool,
    /// A safe stop began within 1 s after the stall.
    pub safe_stop_followed: bool,
    /// The process an injected fault held stopped over it (`stop:P@T+D`): the stack's own doing,
    /// not the host's; out of the host_stall metric and of the host stalls' counts.
    #[serde(default)]
    pub injected: Option<String>,
}

/// How late each stall source was over a stall, ms: serialized as `<loop>_late_ms` keys beside the
/// stall's other fields (a missing key reads as 0).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LateMs(pub PerLoop<f64>);

impl LateMs {
    fn key(l: Loop) -> String {
        format!("{}_late_ms", l.name())
    }
}

impl std::ops::Index<Loop> for LateMs {
    type Output = f64;
    fn index(&self, l: Loop) -> &f64 {
        &self.0[l]
    }
}

impl Serialize for LateMs {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap as _;
        let sources = robot_config::processes::STALL_SOURCES;
        let mut m = s.serialize_map(Some(sources.len()))?;
        for l in sources {
            m.serialize_entry(&Self::key(l), &self.0[l])?;
        }
        m.end()
    }
}

impl<'de> Deserialize<'de> for LateMs {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let m = std::collections::BTreeMap::<String, serde_json::Value>::deserialize(d)?;
        Ok(LateMs(PerLoop::from_fn(|l| {
            m.get(&Self::key(l)).and_then(|v| v.as_f64()).unwrap_or(0.0)
        })))
    }
}
