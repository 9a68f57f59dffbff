//! A throw-away lab for secure zenoh deployments (`quadhil lab-certs`): a certificate
//! authority, a key and certificate per identity (router, plant, controller, watcher) signed by
//! it, a random password per identity with the router's password dictionary, and the zenoh
//! configs of deploy/*.json5 filled in with those paths and passwords. Not for production: the
//! CA key sits next to the certificates, nothing is revoked.

use rcgen::{BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose};
use std::path::{Path, PathBuf};

/// The identities (certificate common names and user names): who may do what is the router's access control (deploy/zenohd.json5).
pub const IDENTITIES: [&str; 4] = ["router", "plant", "controller", "watcher"];

fn password() -> Result<String, String> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes).map_err(|e| format!("no randomness: {e}"))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

fn write(path: &Path, text: &str, secret: bool) -> Result<(), String> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let _ = std::fs::remove_file(path);
    let mode = if secret { 0o600 } else { 0o644 };
    let mut f = std::fs::OpenOptions::new().write(true).create_new(true).mode(mode).open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    f.write_all(text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))
}

/// Why a lab was not made.
#[derive(Debug)]
pub enum LabError {
    /// What was asked cannot be made (a template missing): nothing was written.
    Input(String),
    /// Making it failed part way (a file, the certificate library).
    Make(String),
}

impl std::fmt::Display for LabError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LabError::Input(e) | LabError::Make(e) => f.write_str(e),
        }
    }
}

impl std::error::Error for LabError {}

/// The config template of identity `id` in `templates`.
fn template_name(id: &str) -> String {
    if id == "router" {
        "zenohd.json5".to_string()
    } else {
        format!("{id}.json5")
    }
}

/// Writes the lab into `out` for `san` (plus localhost and 127.0.0.1), filling the configs of
/// `templates`; returns the lab directory (absolute) and the names the certificates are valid for.
/// Every template is read before anything is written.
pub fn make(out: &Path, san: &[String], templates: &Path) -> Result<(PathBuf, Vec<String>), LabError> {
    let mut texts = vec![];
    for id in IDENTITIES {
        let template = templates.join(template_name(id));
        let text = std::fs::read_to_string(&template)
            .map_err(|e| LabError::Input(format!("{}: {e} (--templates names the folder of zenohd.json5, plant.json5, ...)", template.display())))?;
        texts.push(text);
    }
    make_from(out, san, &texts).map_err(LabError::Make)
}

fn make_from(out: &Path, san: &[String], templates: &[String]) -> Result<(PathBuf, Vec<String>), String> {
    let cert_err = |e: rcgen::Error| format!("certificate: {e}");
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let lab = std::fs::canonicalize(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut names = vec!["localhost".to_string(), "127.0.0.1".to_string()];
    names.extend(san.iter().cloned());

    let ca_key = KeyPair::generate().map_err(cert_err)?;
    let mut ca = CertificateParams::new(Vec::<String>::new()).map_err(cert_err)?;
    ca.distinguished_name.push(DnType::CommonName, "quadhil lab CA");
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    let ca_cert = ca.self_signed(&ca_key).map_err(cert_err)?;
    write(&lab.join("ca.pem"), &ca_cert.pem(), false)?;
    write(&lab.join("ca.key"), &ca_key.serialize_pem(), true)?;
    let issuer = Issuer::new(ca, ca_key);

    let mut users = String::new();
    let mut passwords = vec![];
    for id in IDENTITIES {
        let key = KeyPair::generate().map_err(cert_err)?;
        let mut p = CertificateParams::new(names.clone()).map_err(cert_err)?;
        // The access control matches the common name (cert_common_names) on mTLS links.
        p.distinguished_name.push(DnType::CommonName, id);
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature, KeyUsagePurpose::KeyEncipherment];
        // Every identity may both listen (peer mode, the plant) and connect.
        p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        let cert = p.signed_by(&key, &issuer).map_err(cert_err)?;
        write(&lab.join(format!("{id}.pem")), &cert.pem(), false)?;
        write(&lab.join(format!("{id}.key")), &key.serialize_pem(), true)?;
        let pw = password()?;
        users.push_str(&format!("{id}:{pw}\n"));
        passwords.push((id, pw));
    }
    write(&lab.join("users.txt"), &users, true)?;

    let lab_text = lab.display().to_string();
    for ((id, pw), text) in passwords.iter().zip(templates) {
        let filled = text.replace("@LAB@", &lab_text).replace("@PASSWORD@", pw);
        // Configs hold a password: owner-only.
        write(&lab.join(template_name(id)), &filled, true)?;
    }
    Ok((lab, names))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_lab_has_every_file_filled_and_its_secrets_private() {
        let out = std::env::temp_dir().join(format!("quadhil-lab-{}", std::process::id()));
        let templates = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy");
        let (lab, names) = make(&out, &["10.1.2.3".into(), "lab-router".into()], &templates).unwrap();
        assert_eq!(names, ["localhost", "127.0.0.1", "10.1.2.3", "lab-router"]);
        let users = std::fs::read_to_string(lab.join("users.txt")).unwrap();
        for id in IDENTITIES {
            assert!(std::fs::read_to_string(lab.join(format!("{id}.pem"))).unwrap().starts_with("-----BEGIN CERTIFICATE-----"));
            let mode = std::fs::metadata(lab.join(format!("{id}.key"))).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600, "{id}.key");
            assert!(users.lines().any(|l| l.starts_with(&format!("{id}:")) && l.len() == id.len() + 33));
        }
        for config in ["zenohd", "plant", "controller", "watcher"] {
            let text = std::fs::read_to_string(lab.join(format!("{config}.json5"))).unwrap();
            assert!(!text.contains('@') && text.contains(&lab.display().to_string()), "{config}");
        }
        // Fresh randomness each time: two labs share no password.
        let (again, _) = make(&out.join("again"), &[], &templates).unwrap();
        assert_ne!(users, std::fs::read_to_string(again.join("users.txt")).unwrap());
        // Without its templates nothing is written, not even the keys.
        let none = out.join("no-templates");
        assert!(matches!(make(&none, &[], &out.join("nowhere")), Err(LabError::Input(_))));
        assert!(!none.exists());
        let _ = std::fs::remove_dir_all(&out);
    }
}
