//! A throw-away lab for secure zenoh deployments (`quadhil lab-certs`): a certificate
//! authority, one identity per vehicle and role (plant-vK, controller-vK) plus a watcher and the
//! router, each with its own key, certificate and password, and one folder ("bundle") per
//! identity holding only what that host needs: its key, its certificate, the CA certificate,
//! its filled zenoh config and bundle.json. The router's bundle holds the password dictionary
//! and the access control that binds each identity to its vehicle's keys. The CA key sits in a
//! folder of its own, to be kept off the lab hosts. Not a PKI: nothing is revoked.
//!
//! Certificates carry their role: client-only extended key usage for nodes and watchers (none
//! of them can act as a router), server usage only on the router's, with the router's names
//! (validated: DNS names by RFC 1123, IP addresses parsed); validity in days from now.

use rcgen::{BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose, SanType};
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::net::IpAddr;
use std::path::{Path, PathBuf};

/// The router's config template (its access control is filled in per vehicle).
const ROUTER_TEMPLATE: &str = include_str!("../../deploy/zenohd.json5");
/// Every other identity's zenoh config template.
const NODE_TEMPLATE: &str = include_str!("../../deploy/node.json5");

/// The most vehicles a lab (and a fleet) has.
pub const MAX_VEHICLES: u32 = 64;
/// How long certificates are valid unless told (days).
pub const DEFAULT_DAYS: u32 = 30;
/// The longest validity lab-certs makes (days): a lab, not a PKI.
pub const MAX_DAYS: u32 = 3650;
/// The router's QUIC port unless told.
pub const DEFAULT_PORT: u16 = 7447;
/// A bundle's description, in every bundle folder.
pub const BUNDLE_FILE: &str = "bundle.json";
/// bundle.json is small; a larger one is not ours.
const BUNDLE_LIMIT: u64 = 64 * 1024;

/// What an identity may do (the router's access control says it in rules).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LabRole {
    Router,
    Plant,
    Controller,
    Watcher,
}

impl std::fmt::Display for LabRole {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LabRole::Router => "router",
            LabRole::Plant => "plant",
            LabRole::Controller => "controller",
            LabRole::Watcher => "watcher",
        })
    }
}

/// One identity's folder, described by its bundle.json.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bundle {
    /// The certificate's common name and the user name (e.g. "plant-v2").
    pub identity: String,
    pub role: LabRole,
    /// The vehicle a plant or controller identity flies (fleets count from 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vehicle: Option<u32>,
    /// The router's endpoint the identity connects to (quic/HOST:PORT).
    pub router: String,
    /// The zenoh config, a file of this folder.
    pub config: String,
}

/// Why a lab was not made, or a bundle not used.
#[derive(Debug)]
pub enum LabError {
    /// What was asked cannot be made (a flag out of range, an invalid name, a folder in use):
    /// nothing was written.
    Input(String),
    /// Making it failed part way (a file, the certificate library).
    Make(String),
    /// A bundle folder that is not a usable bundle (named, with why).
    Bundle(String),
}

impl std::fmt::Display for LabError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LabError::Input(e) | LabError::Make(e) | LabError::Bundle(e) => f.write_str(e),
        }
    }
}

impl std::error::Error for LabError {}

/// A name the router's certificate is valid for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RouterName {
    Dns(String),
    Ip(IpAddr),
}

impl RouterName {
    /// An IP address, or a host name by RFC 1123 (labels of letters, digits and inner hyphens,
    /// 1 to 63 characters, 253 in all, not all digits at the end: `999.1.1.1` is neither).
    pub fn parse(s: &str) -> Result<RouterName, String> {
        if let Ok(ip) = s.parse::<IpAddr>() {
            return Ok(RouterName::Ip(ip));
        }
        let bad = |why: &str| Err(format!("--san {s:?}: {why} (want an IP address or an RFC 1123 host name)"));
        if s.is_empty() || s.len() > 253 {
            return bad("empty or longer than 253 characters");
        }
        for label in s.split('.') {
            if label.is_empty() || label.len() > 63 {
                return bad("a label empty or longer than 63 characters");
            }
            if !label.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-') {
                return bad("only letters, digits, '-' and '.' are allowed");
            }
            if label.starts_with('-') || label.ends_with('-') {
                return bad("a label starts or ends with '-'");
            }
        }
        if s.rsplit('.').next().is_some_and(|last| last.bytes().all(|b| b.is_ascii_digit())) {
            return bad("all digits at the end, but not an IP address");
        }
        Ok(RouterName::Dns(s.to_ascii_lowercase()))
    }

    fn san(&self) -> Result<SanType, String> {
        Ok(match self {
            RouterName::Ip(ip) => SanType::IpAddress(*ip),
            RouterName::Dns(d) => SanType::DnsName(rcgen::string::Ia5String::try_from(d.as_str()).map_err(|e| format!("{d}: {e}"))?),
        })
    }

    /// `quic/HOST:PORT` for this name.
    pub fn endpoint(&self, port: u16) -> String {
        match self {
            RouterName::Ip(IpAddr::V6(ip)) => format!("quic/[{ip}]:{port}"),
            RouterName::Ip(ip) => format!("quic/{ip}:{port}"),
            RouterName::Dns(d) => format!("quic/{d}:{port}"),
        }
    }
}

impl std::fmt::Display for RouterName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RouterName::Ip(ip) => write!(f, "{ip}"),
            RouterName::Dns(d) => f.write_str(d),
        }
    }
}

/// What `quadhil lab-certs` is asked for, checked before anything is written.
#[derive(Clone, Debug)]
pub struct LabSpec {
    pub vehicles: u32,
    /// The router's names (the first is the endpoint the bundles connect to).
    pub router_names: Vec<RouterName>,
    pub days: u32,
    pub port: u16,
}

impl LabSpec {
    pub fn new(vehicles: u32, san: &[String], days: u32, port: u16) -> Result<LabSpec, LabError> {
        if !(1..=MAX_VEHICLES).contains(&vehicles) {
            return Err(LabError::Input(format!("--vehicles {vehicles}: want 1 to {MAX_VEHICLES}")));
        }
        if !(1..=MAX_DAYS).contains(&days) {
            return Err(LabError::Input(format!("--days {days}: want 1 to {MAX_DAYS}")));
        }
        if port == 0 {
            return Err(LabError::Input("--port 0: the router needs a fixed port the bundles can name".into()));
        }
        if san.is_empty() {
            return Err(LabError::Input("--san: name the router's address (an IP or host name the nodes connect to), e.g. --san 127.0.0.1".into()));
        }
        let mut router_names = vec![];
        for s in san {
            let n = RouterName::parse(s).map_err(LabError::Input)?;
            if !router_names.contains(&n) {
                router_names.push(n);
            }
        }
        Ok(LabSpec { vehicles, router_names, days, port })
    }

    /// Every identity of the lab, the router first.
    pub fn identities(&self) -> Vec<(String, LabRole, Option<u32>)> {
        let mut v = vec![("router".to_string(), LabRole::Router, None)];
        for k in 0..self.vehicles {
            v.push((format!("plant-v{k}"), LabRole::Plant, Some(k)));
            v.push((format!("controller-v{k}"), LabRole::Controller, Some(k)));
        }
        v.push(("watcher".to_string(), LabRole::Watcher, None));
        v
    }

    pub fn router_endpoint(&self) -> String {
        self.router_names.first().map_or_else(String::new, |n| n.endpoint(self.port))
    }
}

/// What was made.
#[derive(Debug)]
pub struct Made {
    /// The lab folder (absolute).
    pub dir: PathBuf,
    /// One folder per identity (names, the router first).
    pub bundles: Vec<String>,
    /// The CA's folder.
    pub ca: PathBuf,
    pub router_endpoint: String,
}

fn password() -> Result<String, String> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes).map_err(|e| format!("no randomness: {e}"))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// Writes a new file (mode 0600 for secrets and 0755 for scripts, else 0644).
fn write(path: &Path, text: &str, mode: u32) -> Result<(), String> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new().write(true).create_new(true).mode(mode).open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    f.write_all(text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))
}

fn folder(path: &Path) -> Result<(), String> {
    use std::os::unix::fs::DirBuilderExt;
    // Owner-only: a bundle holds a key and a password.
    std::fs::DirBuilder::new().mode(0o700).create(path).map_err(|e| format!("{}: {e}", path.display()))
}

/// The router's access control for `spec`'s vehicles (rules, subjects, policies).
fn access_control(spec: &LabSpec) -> (serde_json::Value, serde_json::Value, serde_json::Value) {
    let rule = |id: String, flows: &[&str], messages: &[&str], keys: Vec<String>| json!({ "id": id, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": keys });
    // Declarations carry no data: every lab identity may declare on quadhil/**, so that
    // publishers see their subscribers (the nodes wait for their peer that way); what flows is
    // the puts, queries and replies below.
    let declarations = ["declare_subscriber", "declare_queryable", "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"];
    let mut rules = vec![rule("declare".into(), &["ingress", "egress"], &declarations, vec!["quadhil/**".into()])];
    // Watchers: every vehicle's telemetry, and the status query (read-only).
    rules.push(rule("telemetry-out".into(), &["egress"], &["put"], vec!["quadhil/**/telemetry".into()]));
    rules.push(rule("status-ask".into(), &["ingress"], &["query"], vec!["quadhil/**/status".into()]));
    rules.push(rule("status-answers".into(), &["egress"], &["reply"], vec!["quadhil/**/status".into()]));
    let mut subjects = vec![];
    let mut policies = vec![];
    for (name, role, vehicle) in spec.identities() {
        let own = |key: &str| vec![format!("quadhil/**/v{}/{key}", vehicle.unwrap_or(0))];
        let granted: Vec<String> = match role {
            LabRole::Router => continue,
            LabRole::Watcher => vec!["declare".into(), "telemetry-out".into(), "status-ask".into(), "status-answers".into()],
            // controller-vK puts only vK's commands and receives only vK's states...
            LabRole::Controller => {
                let (put, get) = (format!("{name}-put"), format!("{name}-get"));
                rules.push(rule(put.clone(), &["ingress"], &["put"], own("command")));
                rules.push(rule(get.clone(), &["egress"], &["put"], own("state")));
                vec!["declare".into(), put, get]
            }
            // ...and plant-vK the reverse, plus its telemetry and status.
            LabRole::Plant => {
                let (put, get, serve) = (format!("{name}-put"), format!("{name}-get"), format!("{name}-status"));
                let mut puts = own("state");
                puts.extend(own("telemetry"));
                rules.push(rule(put.clone(), &["ingress"], &["put"], puts));
                rules.push(rule(get.clone(), &["egress"], &["put"], own("command")));
                rules.push(
                    json!({ "id": serve, "permission": "allow", "flows": ["ingress", "egress"], "messages": ["query", "reply"], "key_exprs": own("status") }),
                );
                vec!["declare".into(), put, get, serve]
            }
        };
        subjects.push(json!({ "id": name, "cert_common_names": [name], "usernames": [name] }));
        policies.push(json!({ "id": name, "rules": granted, "subjects": [name] }));
    }
    (json!(rules), json!(subjects), json!(policies))
}

/// Writes the lab for `spec` into `out`, which must not exist yet or be empty. Everything is
/// checked before anything is written.
pub fn make(out: &Path, spec: &LabSpec) -> Result<Made, LabError> {
    if let Ok(mut entries) = std::fs::read_dir(out) {
        if entries.next().is_some() {
            return Err(LabError::Input(format!(
                "--out {}: not empty (a lab's keys are never overwritten: choose a new folder, or remove the old lab)",
                out.display()
            )));
        }
    } else if out.exists() {
        return Err(LabError::Input(format!("--out {}: not a folder", out.display())));
    }
    make_into(out, spec).map_err(LabError::Make)
}

fn make_into(out: &Path, spec: &LabSpec) -> Result<Made, String> {
    let cert_err = |e: rcgen::Error| format!("certificate: {e}");
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let lab = std::fs::canonicalize(out).map_err(|e| format!("{}: {e}", out.display()))?;
    // Valid from a few minutes ago (hosts' clocks differ a little) for `days` days.
    let now = time::OffsetDateTime::now_utc();
    let (not_before, not_after) = (now - time::Duration::minutes(5), now + time::Duration::days(i64::from(spec.days)));
    let validity = |p: &mut CertificateParams| {
        p.not_before = not_before;
        p.not_after = not_after;
    };

    let ca_key = KeyPair::generate().map_err(cert_err)?;
    let mut ca = CertificateParams::new(Vec::<String>::new()).map_err(cert_err)?;
    ca.distinguished_name.push(DnType::CommonName, "quadhil lab CA");
    // It signs the lab's identities, never another CA.
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    validity(&mut ca);
    let ca_cert = ca.self_signed(&ca_key).map_err(cert_err)?;
    let ca_pem = ca_cert.pem();
    let ca_dir = lab.join("ca");
    folder(&ca_dir)?;
    write(&ca_dir.join("ca.pem"), &ca_pem, 0o644)?;
    write(&ca_dir.join("ca.key"), &ca_key.serialize_pem(), 0o600)?;
    write(
        &ca_dir.join("WARNING.txt"),
        "ca.key makes any identity of this lab, the router's included. Copy no part of this folder to a lab host;\n\
         keep it offline, or delete it once the lab is made (a new lab is one `quadhil lab-certs` away).\n",
        0o644,
    )?;
    let issuer = Issuer::new(ca, ca_key);

    let router_endpoint = spec.router_endpoint();
    let mut users = String::new();
    let mut bundles = vec![];
    for (name, role, vehicle) in spec.identities() {
        let key = KeyPair::generate().map_err(cert_err)?;
        let mut p = CertificateParams::new(Vec::<String>::new()).map_err(cert_err)?;
        // The access control matches the common name (cert_common_names) on mTLS links.
        p.distinguished_name.push(DnType::CommonName, name.as_str());
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        validity(&mut p);
        if role == LabRole::Router {
            p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth];
            p.subject_alt_names = spec.router_names.iter().map(RouterName::san).collect::<Result<_, _>>()?;
        } else {
            // A node or a watcher can only connect: nobody accepts it as a router.
            p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ClientAuth];
        }
        let cert = p.signed_by(&key, &issuer).map_err(cert_err)?;
        let dir = lab.join(&name);
        folder(&dir)?;
        write(&dir.join("ca.pem"), &ca_pem, 0o644)?;
        let config = if role == LabRole::Router {
            write(&dir.join("router.pem"), &cert.pem(), 0o644)?;
            write(&dir.join("router.key"), &key.serialize_pem(), 0o600)?;
            write(
                &dir.join("start"),
                "#!/bin/sh\n# The lab's router: zenohd reads ca.pem, router.key, ... relative to its working directory.\ncd \"$(dirname \"$0\")\" && exec zenohd -c zenohd.json5 \"$@\"\n",
                0o755,
            )?;
            "zenohd.json5"
        } else {
            write(&dir.join("identity.pem"), &cert.pem(), 0o644)?;
            write(&dir.join("identity.key"), &key.serialize_pem(), 0o600)?;
            let pw = password()?;
            users.push_str(&format!("{name}:{pw}\n"));
            write(&dir.join("zenoh.json5"), &NODE_TEMPLATE.replace("@IDENTITY@", &name).replace("@PASSWORD@", &pw), 0o600)?;
            "zenoh.json5"
        };
        let bundle = Bundle { identity: name.clone(), role, vehicle, router: router_endpoint.clone(), config: config.into() };
        let text = serde_json::to_string_pretty(&bundle).map_err(|e| format!("bundle.json: {e}"))?;
        write(&dir.join(BUNDLE_FILE), &format!("{text}\n"), 0o644)?;
        bundles.push(name);
    }
    let router = lab.join("router");
    write(&router.join("users.txt"), &users, 0o600)?;
    let (rules, subjects, policies) = access_control(spec);
    let filled = ROUTER_TEMPLATE
        .replace("@PORT@", &spec.port.to_string())
        .replace("@RULES@", &rules.to_string())
        .replace("@SUBJECTS@", &subjects.to_string())
        .replace("@POLICIES@", &policies.to_string());
    write(&router.join("zenohd.json5"), &filled, 0o644)?;
    write(
        &lab.join("README.txt"),
        &format!(
            "A quadhil lab (quadhil lab-certs), valid until {not_after}. One folder per identity: copy each to its own host only.\n\
             router/         the router's host: ./start (zenohd 1.10.2 on {router_endpoint})\n\
             plant-vK/       vehicle K's plant host:      quadhil plant-node --bundle plant-vK ...\n\
             controller-vK/  vehicle K's controller host: quadhil controller-node --bundle controller-vK ...\n\
             watcher/        anyone read-only:            quadhil watch SESSION/vK --bundle watcher\n\
             ca/             the CA key: keep it off every lab host (ca/WARNING.txt)\n"
        ),
        0o644,
    )?;
    Ok(Made { dir: lab, bundles, ca: ca_dir, router_endpoint })
}

/// The vehicle a session names by its last segment (`.../vK`, as fleets name theirs).
pub fn vehicle_of(session: &str) -> Option<u32> {
    let (_, last) = session.rsplit_once('/')?;
    let digits = last.strip_prefix('v')?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

impl Bundle {
    /// Reads and checks DIR/bundle.json; returns it and its config's path.
    pub fn load(dir: &Path) -> Result<(Bundle, PathBuf), LabError> {
        let path = dir.join(BUNDLE_FILE);
        let bad = |why: String| LabError::Bundle(format!("--bundle {}: {why}", path.display()));
        let meta = std::fs::metadata(&path).map_err(|e| bad(format!("{e} (a bundle is a folder that quadhil lab-certs wrote)")))?;
        if meta.len() > BUNDLE_LIMIT {
            return Err(bad(format!("{} bytes: not a bundle description", meta.len())));
        }
        let text = std::fs::read_to_string(&path).map_err(|e| bad(e.to_string()))?;
        let b: Bundle = serde_json::from_str(&text).map_err(|e| bad(format!("line {}: {e}", e.line())))?;
        let simple = |f: &str| !f.is_empty() && !f.contains(['/', '\\', '\0']) && f != "." && f != "..";
        if !simple(&b.config) {
            return Err(bad(format!("config {:?}: want a file of the bundle's own folder", b.config)));
        }
        match (b.role, b.vehicle) {
            (LabRole::Plant | LabRole::Controller, None) => return Err(bad(format!("a {} identity without its vehicle", b.role))),
            (LabRole::Router | LabRole::Watcher, Some(_)) => return Err(bad(format!("a {} identity has no vehicle", b.role))),
            _ => {}
        }
        let config = dir.join(&b.config);
        if !config.is_file() {
            return Err(bad(format!("its config {} is missing", config.display())));
        }
        Ok((b, config))
    }

    /// The session this identity's node runs: a plant's or controller's keys end in its
    /// vehicle's /vK (the only keys the router lets it use), appended when `session` does not
    /// end in it; a session naming another vehicle is refused.
    pub fn session(&self, session: &str) -> Result<String, LabError> {
        let Some(k) = self.vehicle else { return Ok(session.to_string()) };
        match vehicle_of(session) {
            Some(j) if j == k => Ok(session.to_string()),
            Some(j) => Err(LabError::Bundle(format!(
                "--session {session}: names vehicle {j}, but the bundle {} flies vehicle {k} (the router lets it use only .../v{k}/...)",
                self.identity
            ))),
            None => Ok(format!("{session}/v{k}")),
        }
    }

    /// Whether this bundle is for a node of `role`.
    pub fn check_role(&self, role: LabRole) -> Result<(), LabError> {
        if self.role == role {
            Ok(())
        } else {
            Err(LabError::Bundle(format!("the bundle {} is a {} identity, not a {role}'s", self.identity, self.role)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn spec(n: u32, san: &[&str]) -> Result<LabSpec, LabError> {
        LabSpec::new(n, &san.iter().map(|s| s.to_string()).collect::<Vec<_>>(), DEFAULT_DAYS, DEFAULT_PORT)
    }

    #[test]
    fn router_names_are_ip_addresses_or_rfc_1123_host_names() {
        for good in ["10.1.2.3", "::1", "lab-router", "Lab-Router.example.org", "a1.b2", "x"] {
            assert!(RouterName::parse(good).is_ok(), "{good}");
        }
        for bad in ["", "999.1.1.1", "1.2.3", "a b", "a\nb", "\"x\"", "-a", "a-", "a..b", "a.", "*.lab", "a_b", &"a".repeat(64), "é.lab"] {
            assert!(RouterName::parse(bad).is_err(), "{bad:?}");
        }
        assert_eq!(RouterName::parse("::1").unwrap().endpoint(7447), "quic/[::1]:7447");
        assert_eq!(RouterName::parse("Lab").unwrap().endpoint(9), "quic/lab:9");
        assert!(matches!(spec(0, &["x"]), Err(LabError::Input(_))));
        assert!(matches!(spec(MAX_VEHICLES + 1, &["x"]), Err(LabError::Input(_))));
        assert!(matches!(spec(1, &[]), Err(LabError::Input(_))));
        assert!(matches!(LabSpec::new(1, &["x".into()], 0, 1), Err(LabError::Input(_))));
        assert!(matches!(LabSpec::new(1, &["x".into()], MAX_DAYS + 1, 1), Err(LabError::Input(_))));
    }

    #[test]
    fn each_bundle_holds_only_its_own_secrets() {
        let out = std::env::temp_dir().join(format!("quadhil-lab-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let made = make(&out, &spec(2, &["10.1.2.3", "lab-router"]).unwrap()).unwrap();
        assert_eq!(made.bundles, ["router", "plant-v0", "controller-v0", "plant-v1", "controller-v1", "watcher"]);
        assert_eq!(made.router_endpoint, "quic/10.1.2.3:7447");
        let users = std::fs::read_to_string(made.dir.join("router/users.txt")).unwrap();
        for name in &made.bundles[1..] {
            let b = made.dir.join(name);
            let mut files: Vec<String> = std::fs::read_dir(&b).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
            files.sort();
            assert_eq!(files, ["bundle.json", "ca.pem", "identity.key", "identity.pem", "zenoh.json5"], "{name}");
            assert_eq!(std::fs::metadata(b.join("identity.key")).unwrap().permissions().mode() & 0o777, 0o600);
            assert_eq!(std::fs::metadata(&b).unwrap().permissions().mode() & 0o777, 0o700);
            let config = std::fs::read_to_string(b.join("zenoh.json5")).unwrap();
            let pw = users.lines().find_map(|l| l.strip_prefix(&format!("{name}:"))).unwrap();
            assert!(config.contains(pw) && !config.contains('@'), "{name}");
            // No other identity's password, and no absolute path.
            for other in users.lines().filter(|l| !l.starts_with(&format!("{name}:"))) {
                assert!(!config.contains(other.rsplit(':').next().unwrap()), "{name} holds another password");
            }
            assert!(!config.contains(&made.dir.display().to_string()));
            let (bundle, _) = Bundle::load(&b).unwrap();
            assert_eq!(&bundle.identity, name);
        }
        let router: Vec<_> = std::fs::read_dir(made.dir.join("router")).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(router.len(), 7, "{router:?}");
        assert!(made.dir.join("ca/ca.key").exists() && !made.dir.join("router/ca.key").exists());
        // The router's config is complete JSON5 (zenoh parses it below in the lab tests).
        let z = std::fs::read_to_string(made.dir.join("router/zenohd.json5")).unwrap();
        assert!(!z.contains('@') && z.contains("quadhil/**/v1/command") && z.contains("quic/0.0.0.0:7447"));
        // The folder is not made twice: an old lab is never overwritten.
        assert!(matches!(make(&out, &spec(1, &["x"]).unwrap()), Err(LabError::Input(_))));
        let _ = std::fs::remove_dir_all(&out);
    }

    /// The DER of a PEM certificate.
    fn der(pem: &str) -> Vec<u8> {
        let b64: String = pem.lines().filter(|l| !l.starts_with("-----")).collect();
        let value = |c: u8| match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            _ => 63,
        };
        let digits: Vec<u8> = b64.bytes().filter(|&c| c != b'=').map(value).collect();
        digits
            .chunks(4)
            .flat_map(|c| {
                let n = c.iter().enumerate().fold(0u32, |n, (i, &d)| n | (u32::from(d) << (18 - 6 * i)));
                n.to_be_bytes()[1..c.len()].to_vec()
            })
            .collect()
    }

    /// notBefore and notAfter (UTCTime YYMMDDHHMMSSZ, as rcgen writes dates before 2050).
    fn validity(der: &[u8]) -> Vec<time::PrimitiveDateTime> {
        der.windows(15)
            .filter(|w| w[0] == 0x17 && w[1] == 13 && w[14] == b'Z')
            .map(|w| {
                let n = |i: usize| (w[i] - b'0') * 10 + (w[i + 1] - b'0');
                let month = time::Month::try_from(n(4)).unwrap();
                let date = time::Date::from_calendar_date(2000 + i32::from(n(2)), month, n(6)).unwrap();
                date.with_hms(n(8), n(10), n(12)).unwrap()
            })
            .collect()
    }

    #[test]
    fn certificates_carry_their_role_and_a_validity_in_days() {
        let out = std::env::temp_dir().join(format!("quadhil-lab-roles-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let made = make(&out, &LabSpec::new(1, &["10.1.2.3".into()], 7, DEFAULT_PORT).unwrap()).unwrap();
        // id-kp-serverAuth and id-kp-clientAuth (1.3.6.1.5.5.7.3.1 and .2) as DER.
        let oid = |last: u8| vec![0x06, 0x08, 0x2b, 0x06, 0x01, 0x05, 0x05, 0x07, 0x03, last];
        let has = |der: &[u8], needle: &[u8]| der.windows(needle.len()).any(|w| w == needle);
        for (name, file, server) in [("router", "router.pem", true), ("plant-v0", "identity.pem", false), ("watcher", "identity.pem", false)] {
            let der = der(&std::fs::read_to_string(made.dir.join(name).join(file)).unwrap());
            assert_eq!(has(&der, &oid(1)), server, "{name}: server usage");
            assert_eq!(has(&der, &oid(2)), !server, "{name}: client usage");
            // The router's address only on the router's certificate (10.1.2.3 as an IP SAN).
            assert_eq!(has(&der, &[0x87, 0x04, 10, 1, 2, 3]), server, "{name}: SAN");
            let v = validity(&der);
            assert_eq!(v.len(), 2, "{name}");
            let days = (v[1] - v[0]).as_seconds_f64() / 86_400.0;
            assert!((days - 7.0).abs() < 0.01, "{name}: valid {days} days");
        }
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn a_bundle_flies_only_its_own_vehicle() {
        let b = Bundle { identity: "plant-v2".into(), role: LabRole::Plant, vehicle: Some(2), router: "quic/x:1".into(), config: "zenoh.json5".into() };
        assert_eq!(b.session("lab").unwrap(), "lab/v2");
        assert_eq!(b.session("lab/v2").unwrap(), "lab/v2");
        assert_eq!(b.session("lab/v22x").unwrap(), "lab/v22x/v2");
        assert!(b.session("lab/v1").is_err());
        assert!(b.check_role(LabRole::Controller).is_err() && b.check_role(LabRole::Plant).is_ok());
        let w = Bundle { identity: "watcher".into(), role: LabRole::Watcher, vehicle: None, ..b };
        assert_eq!(w.session("lab/v1").unwrap(), "lab/v1");
    }
}
