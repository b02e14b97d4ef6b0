//! `stack-tools fleet certs`: a lab's fleet secured in one command (docs/ZENOH.md, "Security"). A
//! CA, one certificate per robot and viewer (rcgen; the common name is the robot's or viewer's
//! name, which Zenoh's access control takes as the subject), and each one's Zenoh config: mutual
//! TLS, TLS links only, and the access rules by which a robot speaks only for itself and a viewer
//! only listens and asks. Keys are written 0600, every file is new (never one followed through a
//! symlink, never one overwritten).

use std::io::Write as _;
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use serde_json::json;

/// What to write (the command line of `stack-tools fleet certs`).
#[derive(Clone, Debug, clap::Args)]
pub struct Request {
    /// The directory (made 0700 when missing).
    #[arg(long = "ca", value_name = "DIR")]
    pub dir: PathBuf,
    /// A robot's name (its `fleet.robot`). Repeatable.
    #[arg(long = "robot", value_name = "NAME", required = true)]
    pub robots: Vec<String>,
    /// A viewer's name. Repeatable.
    #[arg(long = "viewer", value_name = "NAME", required = true)]
    pub viewers: Vec<String>,
    /// A name or address the robots are reached at, beside localhost, 127.0.0.1 and ::1
    /// (Zenoh checks it on connecting). Repeatable.
    #[arg(long = "host", value_name = "NAME")]
    pub hosts: Vec<String>,
    /// The endpoint each robot listens on (its `[fleet] listen` goes over it).
    #[arg(long, value_name = "ENDPOINT", default_value = "tls/0.0.0.0:7447")]
    pub listen: String,
    /// How long the certificates hold, years.
    #[arg(long, value_name = "YEARS", default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=30))]
    pub years: u16,
}

/// Why the set could not be written.
#[derive(Debug, thiserror::Error)]
pub enum CertsError {
    #[error("{0:?}: a robot or viewer name is 1 to 64 of A-Z, a-z, 0-9, '_' and '-'")]
    Name(String),
    #[error("{0:?} is named twice (robots and viewers share the certificates' names)")]
    Twice(String),
    #[error("at least one --robot and one --viewer")]
    Empty,
    #[error("--host {0:?}: a host name or an address, printable, without spaces")]
    Host(String),
    #[error("--listen {0}")]
    Listen(String),
    #[error("{path}: {cause}")]
    Io {
        path: String,
        #[source]
        cause: std::io::Error,
    },
    #[error("{path} exists: a set is written whole into a directory of its own (remove it first)")]
    Exists { path: String },
    #[error("{path}: not a directory of its own (a symlink, or another user's)")]
    Dir { path: String },
    #[error("making a certificate: {0}")]
    Cert(#[from] rcgen::Error),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CertsError + '_ {
    move |cause| CertsError::Io {
        path: path.display().to_string(),
        cause,
    }
}

impl Request {
    fn check(&self) -> Result<(), CertsError> {
        if self.robots.is_empty() || self.viewers.is_empty() {
            return Err(CertsError::Empty);
        }
        let mut seen = std::collections::BTreeSet::new();
        for n in self.robots.iter().chain(&self.viewers) {
            if !ipc_types::fleet::is_key_safe(n) || n == "ca" {
                return Err(CertsError::Name(n.clone()));
            }
            if !seen.insert(n) {
                return Err(CertsError::Twice(n.clone()));
            }
        }
        for h in &self.hosts {
            if h.is_empty() || h.len() > 253 || !h.bytes().all(|b| b.is_ascii_graphic()) {
                return Err(CertsError::Host(h.clone()));
            }
        }
        robot_config::check_endpoint(&self.listen).map_err(CertsError::Listen)?;
        if !self.listen.starts_with("tls/") {
            return Err(CertsError::Listen(format!(
                "{}: the secure fleet listens on tls/",
                self.listen
            )));
        }
        Ok(())
    }
}

/// The directory: made 0700 when missing; else a directory of this user, not a symlink.
fn directory(dir: &Path) -> Result<PathBuf, CertsError> {
    use std::os::unix::fs::{DirBuilderExt as _, MetadataExt as _};
    match std::fs::symlink_metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => std::fs::DirBuilder::new()
            .mode(0o700)
            .create(dir)
            .map_err(io(dir))?,
        Err(e) => return Err(io(dir)(e)),
        Ok(m) if !m.is_dir() || m.uid() != rustix::process::geteuid().as_raw() => {
            return Err(CertsError::Dir {
                path: dir.display().to_string(),
            });
        }
        Ok(_) => {}
    }
    dir.canonicalize().map_err(io(dir))
}

/// A new file of `mode`, never through a symlink, never over one that exists.
fn write_new(path: &Path, mode: u32, text: &str) -> Result<(), CertsError> {
    use std::os::unix::fs::OpenOptionsExt as _;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(path)
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::AlreadyExists => CertsError::Exists {
                path: path.display().to_string(),
            },
            _ => io(path)(e),
        })?;
    f.write_all(text.as_bytes())
        .and_then(|_| f.sync_all())
        .map_err(io(path))
}

/// This year, from the clock (for the certificates' validity).
fn this_year() -> i32 {
    let s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    1970 + (s / 31_556_952) as i32
}

/// The certificate of `name`, signed by the CA: its PEM and its key's.
fn leaf(
    name: &str,
    hosts: &[String],
    years: u16,
    ca: &Issuer<'_, KeyPair>,
) -> Result<(String, String), CertsError> {
    let mut sans = vec!["localhost".to_string(), "127.0.0.1".into(), "::1".into()];
    sans.extend(hosts.iter().cloned());
    let mut p = CertificateParams::new(sans)?;
    p.distinguished_name.push(DnType::CommonName, name);
    p.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    let y = this_year();
    p.not_before = rcgen::date_time_ymd(y - 1, 1, 1);
    p.not_after = rcgen::date_time_ymd(y + i32::from(years), 1, 1);
    let key = KeyPair::generate()?;
    let cert = p.signed_by(&key, ca)?;
    Ok((cert.pem(), key.serialize_pem()))
}

/// The TLS part of a node's Zenoh config: its certificate both ways, the CA, mutual TLS.
fn tls(dir: &Path, name: &str) -> serde_json::Value {
    let f = |ext: &str| dir.join(format!("{name}.{ext}")).display().to_string();
    json!({
        "protocols": ["tls"],
        "tls": {
            "root_ca_certificate": dir.join("ca.crt").display().to_string(),
            "listen_certificate": f("crt"),
            "listen_private_key": f("key"),
            "connect_certificate": f("crt"),
            "connect_private_key": f("key"),
            "enable_mtls": true,
            "verify_name_on_connect": true,
        }
    })
}

fn rule(id: &str, messages: &[&str], flow: &str, key: &str) -> serde_json::Value {
    json!({"id": id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": [key]})
}

/// Robot `r`'s Zenoh config: it listens on `listen`; it may put, declare queryables and reply
/// only under its own keys, and only to viewers; it takes only subscriptions and queries, and
/// only from viewers.
pub fn robot_config(dir: &Path, r: &str, viewers: &[String], listen: &str) -> serde_json::Value {
    let own = format!("{}/{r}/**", ipc_types::fleet::ROOT);
    let all = format!("{}/**", ipc_types::fleet::ROOT);
    json!({
        "mode": "peer",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": false}},
        "transport": {"link": tls(dir, r)},
        "access_control": {
            "enabled": true,
            "default_permission": "deny",
            "rules": [
                rule("own-keys-out", &["put", "declare_queryable", "reply"], "egress", &own),
                rule("viewers-ask", &["declare_subscriber", "query"], "ingress", &all),
            ],
            "subjects": [{"id": "viewers", "cert_common_names": viewers}],
            "policies": [{"rules": ["own-keys-out", "viewers-ask"], "subjects": ["viewers"]}],
        }
    })
}

/// Viewer `v`'s Zenoh config: it listens on nothing; it may only subscribe and query (robots), and
/// takes from robot R samples, queryables and replies under R's keys only.
pub fn viewer_config(dir: &Path, v: &str, robots: &[String]) -> serde_json::Value {
    let all = format!("{}/**", ipc_types::fleet::ROOT);
    let mut rules = vec![rule(
        "ask",
        &["declare_subscriber", "query"],
        "egress",
        &all,
    )];
    let mut subjects = vec![json!({"id": "robots", "cert_common_names": robots})];
    let mut policies = vec![json!({"rules": ["ask"], "subjects": ["robots"]})];
    for r in robots {
        let own = format!("{}/{r}/**", ipc_types::fleet::ROOT);
        let (rid, sid) = (format!("from-{r}"), format!("robot-{r}"));
        rules.push(rule(
            &rid,
            &["put", "declare_queryable", "reply"],
            "ingress",
            &own,
        ));
        subjects.push(json!({"id": sid, "cert_common_names": [r]}));
        policies.push(json!({"rules": [rid], "subjects": [sid]}));
    }
    json!({
        "mode": "peer",
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": false}},
        "transport": {"link": tls(dir, v)},
        "access_control": {
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        }
    })
}

/// Writes the set; the files written, in order.
pub fn write(req: &Request) -> Result<Vec<PathBuf>, CertsError> {
    req.check()?;
    let dir = directory(&req.dir)?;
    let mut written = Vec::new();
    let mut put = |name: &str, mode: u32, text: &str| -> Result<(), CertsError> {
        let p = dir.join(name);
        write_new(&p, mode, text)?;
        written.push(p);
        Ok(())
    };
    let ca_key = KeyPair::generate()?;
    let mut p = CertificateParams::new(Vec::<String>::new())?;
    p.distinguished_name
        .push(DnType::CommonName, "robot-stack fleet CA");
    p.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let y = this_year();
    p.not_before = rcgen::date_time_ymd(y - 1, 1, 1);
    p.not_after = rcgen::date_time_ymd(y + i32::from(req.years), 1, 1);
    let ca_cert = p.self_signed(&ca_key)?;
    put("ca.key", 0o600, &ca_key.serialize_pem())?;
    put("ca.crt", 0o644, &ca_cert.pem())?;
    let ca = Issuer::new(p, ca_key);
    let pretty = |v: serde_json::Value| serde_json::to_string_pretty(&v).unwrap_or_default() + "\n";
    for r in &req.robots {
        let (crt, key) = leaf(r, &req.hosts, req.years, &ca)?;
        put(&format!("{r}.key"), 0o600, &key)?;
        put(&format!("{r}.crt"), 0o644, &crt)?;
        let c = robot_config(&dir, r, &req.viewers, &req.listen);
        put(&format!("{r}.json5"), 0o644, &pretty(c))?;
    }
    for v in &req.viewers {
        let (crt, key) = leaf(v, &req.hosts, req.years, &ca)?;
        put(&format!("{v}.key"), 0o600, &key)?;
        put(&format!("{v}.crt"), 0o644, &crt)?;
        put(
            &format!("{v}.json5"),
            0o644,
            &pretty(viewer_config(&dir, v, &req.robots)),
        )?;
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(dir: &Path) -> Request {
        Request {
            dir: dir.to_path_buf(),
            robots: vec!["rig-1".into(), "rig-2".into()],
            viewers: vec!["lab".into()],
            hosts: vec!["10.0.0.21".into()],
            listen: "tls/0.0.0.0:7447".into(),
            years: 2,
        }
    }

    #[test]
    fn a_set_is_written_keys_0600_and_its_configs_are_secure_by_the_stacks_rule() {
        use std::os::unix::fs::PermissionsExt as _;
        let tmp = std::env::temp_dir().join(format!("certs-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        let files = write(&req(&tmp)).unwrap();
        assert_eq!(files.len(), 2 + 3 * 3);
        for f in &files {
            let mode = std::fs::metadata(f).unwrap().permissions().mode() & 0o777;
            let key = f.extension().is_some_and(|e| e == "key");
            assert_eq!(mode, if key { 0o600 } else { 0o644 }, "{}", f.display());
        }
        // Each config is one the stack's rule calls authenticated, past loopback.
        for n in ["rig-1", "lab"] {
            let text = std::fs::read_to_string(tmp.join(format!("{n}.json5"))).unwrap();
            let fleet = robot_config::Fleet {
                connect: vec!["tls/10.0.0.21:7447".into()],
                ..Default::default()
            };
            let t = robot_config::fleet_security::transport(&fleet, Some(&text)).unwrap();
            assert!(t.authenticated, "{n}: {:?}", t.missing);
        }
        // A second set into the same directory is refused, nothing overwritten.
        let before = std::fs::read(tmp.join("ca.key")).unwrap();
        assert!(matches!(write(&req(&tmp)), Err(CertsError::Exists { .. })));
        assert_eq!(std::fs::read(tmp.join("ca.key")).unwrap(), before);
        std::fs::remove_dir_all(&tmp).unwrap();
    }

    #[test]
    fn the_documented_robot_file_is_the_one_certs_writes() {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/fleet-zenoh.json5"),
        )
        .unwrap();
        let documented: serde_json::Value = json5::from_str(&text).unwrap();
        let dir = Path::new("/etc/robot-stack/fleet");
        let written = robot_config(dir, "rig-1", &["lab".into()], "tls/0.0.0.0:7447");
        assert_eq!(documented, written);
    }

    #[test]
    fn bad_names_and_a_symlinked_directory_are_refused() {
        let tmp = std::env::temp_dir().join(format!("certs-bad-{}", std::process::id()));
        let mut r = req(&tmp);
        r.robots.push("a/b".into());
        assert!(matches!(write(&r), Err(CertsError::Name(_))));
        let mut r = req(&tmp);
        r.viewers.push("rig-1".into());
        assert!(matches!(write(&r), Err(CertsError::Twice(_))));
        let link = std::env::temp_dir().join(format!("certs-link-{}", std::process::id()));
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink("/tmp", &link).unwrap();
        assert!(matches!(write(&req(&link)), Err(CertsError::Dir { .. })));
        std::fs::remove_file(&link).unwrap();
    }
}
