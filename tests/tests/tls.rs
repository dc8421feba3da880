//! TLS over a real handshake, with a private CA made here: the CLI and the worker trust
//! it with `--tls-ca`; without it they refuse the server; a bad certificate or key stops
//! the coordinator at start-up with the file named.

use neatwalk_tests::{Cluster, scratch};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

fn openssl(dir: &Path, args: &[&str]) -> bool {
    Command::new("openssl").current_dir(dir).args(args).output().is_ok_and(|o| o.status.success())
}

/// A CA and a server certificate for localhost signed by it; false without openssl.
fn make_certs(dir: &Path) -> bool {
    std::fs::write(dir.join("san.ext"), "subjectAltName=DNS:localhost,IP:127.0.0.1\n").unwrap();
    openssl(
        dir,
        &[
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-keyout",
            "ca.key",
            "-out",
            "ca.pem",
            "-days",
            "2",
            "-subj",
            "/CN=neatwalk test CA",
        ],
    ) && openssl(
        dir,
        &[
            "req",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-keyout",
            "server.key",
            "-out",
            "server.csr",
            "-subj",
            "/CN=localhost",
        ],
    ) && openssl(
        dir,
        &[
            "x509",
            "-req",
            "-in",
            "server.csr",
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca.key",
            "-CAcreateserial",
            "-out",
            "server.pem",
            "-days",
            "2",
            "-extfile",
            "san.ext",
        ],
    ) && openssl(
        dir,
        &["req", "-newkey", "rsa:2048", "-nodes", "-keyout", "other.key", "-out", "other.csr", "-subj", "/CN=other"],
    )
}

#[test]
fn tls_with_a_private_ca() {
    let dir = scratch("tls-certs");
    if Command::new("openssl").arg("version").output().is_err() || !make_certs(&dir) {
        eprintln!("SKIPPED: no working openssl to make a test CA");
        return;
    }
    let mut c = Cluster::new("tls");
    c.tls = Some((dir.join("server.pem"), dir.join("server.key")));
    c.ca = Some(dir.join("ca.pem"));
    c.start_coordinator().unwrap();
    // Without the CA the server's certificate is not trusted.
    let untrusted = Command::new(neatwalk_tests::bin("coordinator"))
        .args(["--addr", &c.addr(), "health"])
        .env_remove("NEATWALK_TLS_CA")
        .env_remove("SSL_CERT_FILE")
        .output()
        .unwrap();
    assert!(!untrusted.status.success(), "a private CA's certificate must not be trusted by default");
    // A worker and the CLI with --tls-ca: a whole experiment over TLS.
    c.add_worker(1).unwrap();
    let id = c
        .submit("[experiment]\ntask = \"xor\"\nseed = 2\n[budget]\ngenerations = 5\n[neat]\npreset = \"canonical\"\n")
        .unwrap();
    c.wait_finished(&id, Duration::from_secs(120)).unwrap();

    // A garbage certificate and a key that is not the certificate's: refused at start-up.
    std::fs::write(
        dir.join("garbage.pem"),
        "-----BEGIN CERTIFICATE-----\nnot base64 at all\n-----END CERTIFICATE-----\n",
    )
    .unwrap();
    for (cert, key, named) in [("garbage.pem", "server.key", "--tls-cert"), ("server.pem", "other.key", "--tls-key")] {
        let mut bad = Cluster::new("tls-bad");
        bad.tls = Some((dir.join(cert), dir.join(key)));
        let e = bad.start_coordinator().unwrap_err().to_string();
        assert!(e.contains(named) && e.contains("exited"), "{cert}/{key}: {e}");
    }
}
