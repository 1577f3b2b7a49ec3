//! Who gets in, against a real `radiant serve` on loopback with tokens off
//! (issue 15, points 1, 5 and 8): one server per data folder; JSON bodies
//! need their Content-Type; a `Host` that is not loopback is refused (DNS
//! rebinding); other origins' pages cannot change anything unless
//! `--cors-origin` allows them; slow clients are cut off and capped.

use crate::common::http::{authority, parse, send};
use crate::common::process::{radiant, serve, Reap, Serve};
use crate::common::server::temp_dir;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

fn spawn(dir: &Path, extra: &[&str]) -> Serve {
    let mut cmd = radiant();
    cmd.args(["serve", "--addr", "127.0.0.1:0", "--concurrency", "1"])
        .arg("--data-dir")
        .arg(dir)
        .args(extra)
        .stderr(Stdio::null());
    serve(cmd)
}

const JOB: &str = r#"{"scene":"cornell-box","settings":{"spp":1,"resolution":[4,4]}}"#;

#[test]
fn a_second_server_on_the_same_data_dir_refuses_to_start() {
    let dir = temp_dir("door-lock");
    let first = spawn(&dir, &[]);
    let mut second = Reap(
        radiant()
            .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
            .arg(&dir)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // It must exit by itself, at once; one that serves is a failure.
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = second.0.try_wait().unwrap() {
            break st;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "a second server is running on the same data dir"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(!status.success(), "the second server exited 0");
    let mut err = String::new();
    second
        .0
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(
        err.contains("is in use by another radiant server")
            && err.contains(&format!("process {}", first.child.0.id())),
        "{err}"
    );
    // The lock is the OS's: kill -9 releases it, and a new server starts.
    drop(first);
    let again = spawn(&dir, &[]);
    let a = send(
        &authority(&again.base),
        "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1",
        b"",
    );
    assert_eq!(a.status, 200);
    drop(again);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn json_bodies_need_their_content_type() {
    let dir = temp_dir("door-ct");
    let s = spawn(&dir, &[]);
    let addr = authority(&s.base);
    // What a page's plain fetch() or <form> can send without a preflight.
    for ct in [
        "",
        "Content-Type: text/plain\r\n",
        "Content-Type: application/x-www-form-urlencoded\r\n",
    ] {
        let head = format!("POST /v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\n{ct}");
        let a = send(&addr, head.trim_end(), JOB.as_bytes());
        assert_eq!(
            a.status,
            415,
            "{ct:?}: {}",
            String::from_utf8_lossy(&a.body)
        );
        assert_eq!(a.json()["error"]["code"], "unsupported_media_type");
    }
    for uri in ["/v1/comparisons", "/v1/events/share"] {
        let a = send(
            &addr,
            &format!("POST {uri} HTTP/1.1\r\nHost: 127.0.0.1"),
            br#"{"ttl_s": 60}"#,
        );
        assert_eq!(a.status, 415, "{uri}");
    }
    let a = send(
        &addr,
        "POST /v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json",
        JOB.as_bytes(),
    );
    assert_eq!(a.status, 201, "{}", String::from_utf8_lossy(&a.body));
    drop(s);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn on_loopback_without_tokens_only_loopback_hosts_are_served() {
    let dir = temp_dir("door-host");
    let s = spawn(&dir, &["--allowed-host", "render.lan"]);
    let addr = authority(&s.base);
    let port = addr.rsplit(':').next().unwrap().to_string();
    for host in [
        format!("127.0.0.1:{port}"),
        format!("localhost:{port}"),
        format!("[::1]:{port}"),
        "render.lan".to_string(),
    ] {
        let a = send(
            &addr,
            &format!("GET /v1/jobs HTTP/1.1\r\nHost: {host}"),
            b"",
        );
        assert_eq!(a.status, 200, "{host}");
    }
    // A rebound DNS name: the page's requests carry the attacker's name.
    for host in [
        "evil.example",
        "evil.example:8080",
        "127.0.0.1.evil.example",
        "10.0.0.1",
    ] {
        for head in [
            format!("GET /v1/jobs HTTP/1.1\r\nHost: {host}"),
            format!("POST /v1/jobs HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json"),
        ] {
            let a = send(&addr, &head, JOB.as_bytes());
            assert_eq!(a.status, 403, "{head}");
            assert_eq!(a.json()["error"]["code"], "host_not_allowed", "{head}");
        }
    }
    drop(s);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn other_origins_cannot_change_anything_unless_allowed() {
    let dir = temp_dir("door-origin");
    let s = spawn(&dir, &["--cors-origin", "https://dash.example"]);
    let addr = authority(&s.base);
    let post = |origin: &str| {
        send(
            &addr,
            &format!(
                "POST /v1/jobs HTTP/1.1\r\nHost: {addr}\r\nOrigin: {origin}\r\nContent-Type: application/json"
            ),
            JOB.as_bytes(),
        )
    };
    for origin in ["https://evil.example", "null", "http://127.0.0.1:1"] {
        let a = post(origin);
        assert_eq!(a.status, 403, "{origin}");
        assert_eq!(a.json()["error"]["code"], "cross_origin", "{origin}");
    }
    // The dashboard's own origin, and the allowed one.
    assert_eq!(post(&format!("http://{addr}")).status, 201);
    let a = post("https://dash.example");
    assert_eq!(a.status, 201);
    assert_eq!(
        a.header("access-control-allow-origin"),
        Some("https://dash.example")
    );
    // Reading is not changing: a GET from any page gets its answer (which
    // the browser keeps from the page without CORS headers).
    let a = send(
        &addr,
        &format!("GET /v1/jobs HTTP/1.1\r\nHost: {addr}\r\nOrigin: https://evil.example"),
        b"",
    );
    assert_eq!(a.status, 200);
    assert_eq!(a.header("access-control-allow-origin"), None);
    drop(s);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Reads until the server closes the connection or `limit` passes; true
/// if it closed.
fn closed_within(s: &mut TcpStream, limit: Duration) -> bool {
    s.set_read_timeout(Some(limit)).unwrap();
    let mut buf = [0u8; 4096];
    loop {
        match s.read(&mut buf) {
            Ok(0) => return true,
            Ok(_) => continue,
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => return true,
            Err(_) => return false,
        }
    }
}

#[test]
fn slow_clients_are_cut_off_and_capped() {
    let dir = temp_dir("door-slow");
    let s = spawn(
        &dir,
        &[
            "--header-timeout-s",
            "1",
            "--body-timeout-s",
            "1",
            "--max-connections",
            "4",
        ],
    );
    let addr = authority(&s.base);
    // Half-sent headers: each connection is closed after the timeout.
    let mut slow: Vec<TcpStream> = (0..4)
        .map(|_| {
            let mut c = TcpStream::connect(&addr).unwrap();
            c.write_all(b"GET /v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
                .unwrap();
            c
        })
        .collect();
    // Meanwhile the cap holds: a fifth client waits until one goes.
    let t0 = Instant::now();
    let a = send(&addr, "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1", b"");
    let waited = t0.elapsed();
    assert_eq!(a.status, 200);
    assert!(
        waited >= Duration::from_millis(500),
        "served at once ({waited:?}) though 4 connections were open"
    );
    for (i, c) in slow.iter_mut().enumerate() {
        assert!(
            closed_within(c, Duration::from_secs(10)),
            "slow connection {i} still open"
        );
    }
    // A body that stops halfway is a 408, and the connection goes.
    let mut c = TcpStream::connect(&addr).unwrap();
    c.write_all(
        b"POST /v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{\"scene\":",
    )
    .unwrap();
    c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut raw = Vec::new();
    let _ = c.read_to_end(&mut raw);
    let a = parse(&raw);
    assert_eq!(a.status, 408, "{}", String::from_utf8_lossy(&raw));
    assert_eq!(a.json()["error"]["code"], "request_timeout");
    // And the server is still there for everyone else.
    let a = send(&addr, "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1", b"");
    assert_eq!(a.status, 200);
    drop(s);
    let _ = std::fs::remove_dir_all(&dir);
}
