//! Who may reach the fleet, decided before the bridge starts (issue 44): the endpoints the bridge
//! will really use (the `[fleet]` fields over the user's Zenoh file), and whether that file gives
//! mutual TLS and Zenoh's access control. Past loopback a fleet without both is refused unless the
//! config says `fleet.security = "insecure-plain-tcp"`. Pure: the file's text is handed in (the
//! caller reads it as the stack reads every hostile file), and nothing here opens anything.

use crate::{FLEET_DEFAULT_LISTEN, Fleet, FleetMode, FleetSecurity};
use serde_json::Value;

/// The endpoints and the security of a bridge's (or a viewer's) Zenoh session.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Transport {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// Every link is TLS with a client certificate checked against the CA, and Zenoh's access
    /// control is on, deny by default: every peer it hears is authenticated.
    pub authenticated: bool,
    /// What falls short of `authenticated` (empty when it is).
    pub missing: Vec<String>,
}

/// Why a fleet may not start as configured.
#[derive(Debug, thiserror::Error)]
pub enum SecurityError {
    #[error("fleet.zenoh_config: not a Zenoh config (JSON5): {0}")]
    NotJson5(#[source] json5::Error),
    #[error(
        "fleet: {why}, and the Zenoh config has no {missing}: refused (anyone who reaches it could \
         read the run and forge a safe stop). Give fleet.zenoh_config a file with mutual TLS and \
         access control (`stack-tools fleet certs` writes one; docs/ZENOH.md, \"Security\"), or, \
         knowing that, set fleet.security = \"insecure-plain-tcp\""
    )]
    Insecure { why: String, missing: String },
}

/// Whether an endpoint (`tcp/127.0.0.1:7447`, `tls/[::1]:7447#iface=lo`) is on loopback only.
pub fn is_loopback(endpoint: &str) -> bool {
    let addr = endpoint.split_once('/').map_or(endpoint, |(_, a)| a);
    let addr = addr.split(['#', '?']).next().unwrap_or("");
    let host = match addr.strip_prefix('[') {
        Some(rest) => rest.split(']').next().unwrap_or(""),
        None => addr.rsplit_once(':').map_or(addr, |(h, _)| h),
    };
    host == "localhost"
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// The protocol of an endpoint (`tcp`, `tls`).
fn protocol(endpoint: &str) -> &str {
    endpoint.split_once('/').map_or("", |(p, _)| p)
}

/// The value at `path` (`a/b/c`) of a JSON tree.
fn at<'a>(v: &'a Value, path: &str) -> Option<&'a Value> {
    path.split('/').try_fold(v, |v, k| v.get(k))
}

/// A list of endpoints in a Zenoh file: a list, or one per mode (`{ peer: [...], router: [...] }`).
fn endpoints(v: Option<&Value>, mode: FleetMode) -> Vec<String> {
    let strings = |v: &Value| -> Vec<String> {
        v.as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|e| e.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default()
    };
    match v {
        Some(Value::Array(_)) => strings(v.unwrap_or(&Value::Null)),
        Some(Value::Object(o)) => o.get(mode.name()).map(strings).unwrap_or_default(),
        _ => Vec::new(),
    }
}

/// What a Zenoh file lacks for mutual TLS and access control, deny by default.
fn missing_in(file: Option<&Value>) -> Vec<String> {
    let Some(f) = file else {
        return vec!["fleet.zenoh_config (mutual TLS and access control)".into()];
    };
    let mut m = Vec::new();
    let tls = at(f, "transport/link/tls");
    let set = |k: &str| tls.and_then(|t| t.get(k)).is_some_and(|v| !v.is_null());
    if tls.and_then(|t| t.get("enable_mtls")) != Some(&Value::Bool(true)) {
        m.push("transport.link.tls.enable_mtls = true".into());
    }
    if !set("root_ca_certificate") && !set("root_ca_certificate_base64") {
        m.push("transport.link.tls.root_ca_certificate".into());
    }
    if at(f, "access_control/enabled") != Some(&Value::Bool(true)) {
        m.push("access_control.enabled = true".into());
    }
    if at(f, "access_control/default_permission").and_then(Value::as_str) != Some("deny") {
        m.push("access_control.default_permission = \"deny\"".into());
    }
    m
}

/// The text of a Zenoh file, read as JSON5 (Zenoh's own parser's crate).
fn parse(file: Option<&str>) -> Result<Option<Value>, SecurityError> {
    file.map(json5::from_str::<Value>)
        .transpose()
        .map_err(SecurityError::NotJson5)
}

/// The bridge's default endpoint: loopback, in TLS when the file gives TLS.
fn default_endpoint(tls: bool) -> String {
    match tls {
        true => FLEET_DEFAULT_LISTEN.replacen("tcp/", "tls/", 1),
        false => FLEET_DEFAULT_LISTEN.to_string(),
    }
}

/// What each endpoint that is not TLS lacks.
fn not_tls<'a>(endpoints: impl IntoIterator<Item = &'a String>) -> Vec<String> {
    endpoints
        .into_iter()
        .filter(|e| protocol(e) != "tls")
        .map(|e| format!("TLS on {e} (it is not tls/)"))
        .collect()
}

/// The session `fleet` asks for, with `file` the text of its Zenoh file (`fleet.zenoh_config`):
/// the endpoints (the `[fleet]` lists when given, else the file's, else the bridge's default:
/// loopback), whether every link is authenticated, and an error when the config may not start
/// (past loopback, or `security = "mtls"`, without mutual TLS and access control).
pub fn transport(fleet: &Fleet, file: Option<&str>) -> Result<Transport, SecurityError> {
    let file = parse(file)?;
    let mut missing = missing_in(file.as_ref());
    let from_file = |k: &str| endpoints(file.as_ref().and_then(|f| at(f, k)), fleet.mode);
    let listen = if !fleet.listen.is_empty() {
        fleet.listen.clone()
    } else {
        match from_file("listen/endpoints") {
            l if !l.is_empty() => l,
            _ => vec![default_endpoint(missing.is_empty())],
        }
    };
    let connect = if fleet.connect.is_empty() {
        from_file("connect/endpoints")
    } else {
        fleet.connect.clone()
    };
    let all = || listen.iter().chain(&connect);
    missing.extend(not_tls(all()));
    let past = all().find(|e| !is_loopback(e));
    let why = match (fleet.security, past) {
        (FleetSecurity::InsecurePlainTcp, _) => None,
        (FleetSecurity::Mtls, _) => Some("fleet.security is \"mtls\"".to_string()),
        (FleetSecurity::Auto, Some(e)) => Some(format!("{e} is past loopback")),
        (FleetSecurity::Auto, None) => None,
    };
    if let Some(why) = why
        && !missing.is_empty()
    {
        return Err(SecurityError::Insecure {
            why,
            missing: missing.join(", "),
        });
    }
    Ok(Transport {
        listen,
        connect,
        authenticated: missing.is_empty(),
        missing,
    })
}

/// The session of a viewer (`stack-tools fleet`): it listens on nothing and connects to `connect`
/// (else the file's endpoints, else the bridge's default, in TLS when the file gives TLS). It is
/// never refused (it publishes nothing); whether it is authenticated is what its table shows.
pub fn viewer(file: Option<&str>, connect: &[String]) -> Result<Transport, SecurityError> {
    let file = parse(file)?;
    let mut missing = missing_in(file.as_ref());
    let connect = match connect {
        [] => match endpoints(
            file.as_ref().and_then(|f| at(f, "connect/endpoints")),
            FleetMode::Peer,
        ) {
            c if !c.is_empty() => c,
            _ => vec![default_endpoint(missing.is_empty())],
        },
        c => c.to_vec(),
    };
    missing.extend(not_tls(&connect));
    Ok(Transport {
        listen: Vec::new(),
        connect,
        authenticated: missing.is_empty(),
        missing,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const SECURE: &str = r#"{
        transport: { link: { tls: { root_ca_certificate: "/x/ca.crt", enable_mtls: true } } },
        access_control: { enabled: true, default_permission: "deny" },
        listen: { endpoints: ["tls/0.0.0.0:7447"] },
    }"#;

    #[test]
    fn loopback_is_127_8_the_v6_one_and_localhost_only() {
        for e in [
            "tcp/127.0.0.1:7447",
            "tls/127.3.4.5:1",
            "tcp/[::1]:7447",
            "tls/localhost:7447#iface=lo",
        ] {
            assert!(is_loopback(e), "{e}");
        }
        for e in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tls/10.0.0.2:7447",
            "tcp/robot.lab:7447",
            "tcp/127.0.0.1.evil:1",
        ] {
            assert!(!is_loopback(e), "{e}");
        }
    }

    #[test]
    fn plain_tcp_on_loopback_starts_and_is_not_authenticated() {
        let t = transport(&Fleet::default(), None).unwrap();
        assert_eq!(t.listen, [FLEET_DEFAULT_LISTEN]);
        assert!(!t.authenticated);
    }

    #[test]
    fn plain_tcp_past_loopback_is_refused_unless_said_insecure() {
        let mut f = Fleet {
            listen: vec!["tcp/0.0.0.0:7447".into()],
            ..Fleet::default()
        };
        let e = transport(&f, None).unwrap_err().to_string();
        assert!(e.contains("tcp/0.0.0.0:7447 is past loopback"), "{e}");
        assert!(e.contains("insecure-plain-tcp"), "{e}");
        f.security = FleetSecurity::InsecurePlainTcp;
        assert!(!transport(&f, None).unwrap().authenticated);
        // A connect past loopback is judged as a listen is.
        let f = Fleet {
            connect: vec!["tcp/10.0.0.9:7447".into()],
            ..Fleet::default()
        };
        assert!(transport(&f, None).is_err());
    }

    #[test]
    fn a_file_with_mtls_and_deny_by_default_passes_past_loopback() {
        let t = transport(&Fleet::default(), Some(SECURE)).unwrap();
        assert_eq!(t.listen, ["tls/0.0.0.0:7447"]);
        assert!(t.authenticated, "{:?}", t.missing);
        // Each thing the file lacks is named.
        let no_acl = SECURE.replace("\"deny\"", "\"allow\"");
        let e = transport(&Fleet::default(), Some(&no_acl)).unwrap_err();
        assert!(e.to_string().contains("default_permission"), "{e}");
        let no_mtls = SECURE.replace("enable_mtls: true", "enable_mtls: false");
        assert!(transport(&Fleet::default(), Some(&no_mtls)).is_err());
        // A tcp endpoint beside TLS is not authenticated.
        let f = Fleet {
            listen: vec!["tcp/0.0.0.0:7448".into()],
            ..Fleet::default()
        };
        assert!(transport(&f, Some(SECURE)).is_err());
    }

    #[test]
    fn mtls_is_forced_on_loopback_and_a_secure_file_defaults_to_tls_on_loopback() {
        let mut f = Fleet {
            security: FleetSecurity::Mtls,
            ..Fleet::default()
        };
        assert!(transport(&f, None).is_err());
        let file = SECURE.replace("listen: { endpoints: [\"tls/0.0.0.0:7447\"] },", "");
        let t = transport(&f, Some(&file)).unwrap();
        assert_eq!(t.listen, ["tls/127.0.0.1:7447"]);
        f.listen = vec!["tls/127.0.0.1:17000".into()];
        assert!(transport(&f, Some(&file)).unwrap().authenticated);
    }

    #[test]
    fn a_viewer_listens_on_nothing_and_connects_where_told() {
        let t = viewer(None, &[]).unwrap();
        assert!(t.listen.is_empty());
        assert_eq!(t.connect, [FLEET_DEFAULT_LISTEN]);
        let secure_viewer = SECURE.replace("listen: { endpoints: [\"tls/0.0.0.0:7447\"] },", "");
        assert_eq!(
            viewer(Some(&secure_viewer), &[]).unwrap().connect,
            ["tls/127.0.0.1:7447"]
        );
        let t = viewer(Some(SECURE), &["tls/10.0.0.3:7447".into()]).unwrap();
        assert_eq!(t.connect, ["tls/10.0.0.3:7447"]);
        assert!(t.authenticated);
        assert!(
            !viewer(None, &["tcp/10.0.0.3:7447".into()])
                .unwrap()
                .authenticated
        );
    }

    #[test]
    fn junk_files_are_errors_not_panics() {
        for junk in ["", "{", "[1,2", "{listen: 3}", "\u{0}", "{transport: []}"] {
            let _ = transport(&Fleet::default(), Some(junk));
        }
        let per_mode = r#"{ listen: { endpoints: { peer: ["tcp/10.1.1.1:1"], router: [] } } }"#;
        assert!(transport(&Fleet::default(), Some(per_mode)).is_err());
    }

    proptest::proptest! {
        /// Hostile text in the Zenoh file or the endpoints: an answer or an error, never a panic.
        #[test]
        fn any_file_and_endpoints_are_judged_without_a_panic(
            file in proptest::option::of(".{0,400}"),
            listen in proptest::collection::vec("(tcp|tls|udp)/.{0,40}", 0..3),
            connect in proptest::collection::vec(".{0,40}", 0..3),
        ) {
            let f = Fleet { listen, connect: connect.clone(), ..Fleet::default() };
            let _ = transport(&f, file.as_deref());
            let _ = viewer(file.as_deref(), &connect);
            for e in f.listen.iter().chain(&connect) {
                let _ = is_loopback(e);
            }
        }

        /// Nesting and shapes Zenoh's files can take, with a secure core: judged, no panic.
        #[test]
        fn any_shape_around_a_secure_core_is_judged(
            extra in "[a-z]{1,8}",
            depth in 0usize..64,
        ) {
            let nested = format!("{}1{}", "[".repeat(depth), "]".repeat(depth));
            let file = SECURE.replacen('{', &format!("{{ {extra}: {nested},"), 1);
            let _ = transport(&Fleet::default(), Some(&file));
        }
    }
}
