//! `radiant serve` and `radiant healthcheck` as processes: a generated
//! token is printed once and works, the health probe needs no token, and
//! bad configuration stops the server with a clear message.

use crate::common::process::{radiant, Reap};
use std::io::{BufRead, BufReader};
use std::process::Stdio;

fn temp_dir() -> std::path::PathBuf {
    crate::common::server::temp_dir("cli")
}

#[tokio::test]
async fn a_generated_token_is_printed_once_and_the_health_probe_needs_none() {
    let dir = temp_dir();
    let mut child = radiant()
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--auth",
            "on",
            "--data-dir",
        ])
        .arg(dir.join("data"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let server = Reap(child);
    let mut lines = BufReader::new(out).lines();
    let first = lines.next().unwrap().unwrap();
    let addr = first
        .strip_prefix("radiant: listening on http://")
        .unwrap_or_else(|| panic!("{first}"))
        .to_string();
    let second = lines.next().unwrap().unwrap();
    assert!(
        second.starts_with("radiant: access token (generated"),
        "{second}"
    );
    let token = second.rsplit(": ").next().unwrap().to_string();
    assert_eq!(token.len(), 64, "32 random bytes in hex: {token}");
    assert!(token.chars().all(|c| c.is_ascii_hexdigit()));

    let http = reqwest::Client::new();
    let r = http
        .get(format!("http://{addr}/v1/jobs"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);
    assert_eq!(r.headers()["www-authenticate"], "Bearer realm=\"radiant\"");
    let r = http
        .get(format!("http://{addr}/v1/jobs"))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);

    let probe = radiant()
        .args(["healthcheck", "--addr", &addr])
        .output()
        .unwrap();
    assert!(probe.status.success(), "{probe:?}");
    let port = addr.rsplit(':').next().unwrap();
    let any = radiant()
        .args(["healthcheck"])
        .env("RADIANT_ADDR", format!("0.0.0.0:{port}"))
        .output()
        .unwrap();
    assert!(
        any.status.success(),
        "0.0.0.0 is asked on loopback: {any:?}"
    );
    drop(server);
    let down = radiant()
        .args(["healthcheck", "--addr", &addr, "--timeout-s", "2"])
        .output()
        .unwrap();
    assert!(!down.status.success());
    assert!(
        String::from_utf8_lossy(&down.stderr).contains("cannot connect"),
        "{down:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_tokens_and_origins_stop_serve_with_a_clear_error() {
    let dir = temp_dir();
    let cases: [(&[&str], &str); 3] = [
        (&["--token", "short"], "at least 16"),
        (
            &["--cors-origin", "dash.example.com"],
            "must start with http",
        ),
        (
            &["--token-file", "/nonexistent/radiant-token"],
            "cannot read the token file",
        ),
    ];
    for (args, message) in cases {
        let out = radiant()
            .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
            .arg(dir.join("data"))
            .args(args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(message), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
