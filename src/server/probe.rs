//! `radiant healthcheck`: asks a running server's `/healthz` and exits 0
//! when it answers 200. For container HEALTHCHECKs, so a runtime image
//! needs no curl: plain HTTP/1.1 over a std TCP socket, with timeouts.

use anyhow::Context;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::time::Duration;

/// Options of `radiant healthcheck`.
#[derive(Debug, Clone, clap::Args)]
pub struct HealthcheckArgs {
    /// The server's address, as given to `serve --addr` (an unspecified
    /// address such as 0.0.0.0 is asked on loopback).
    #[arg(long, default_value = "127.0.0.1:8080", env = "RADIANT_ADDR")]
    pub addr: String,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 3.0)]
    pub timeout_s: f64,
}

/// Runs the probe; an error (printed by main) means unhealthy.
pub fn healthcheck(args: HealthcheckArgs) -> anyhow::Result<()> {
    let mut addr: SocketAddr = args
        .addr
        .to_socket_addrs()
        .with_context(|| {
            format!(
                "--addr {:?} is not an address like 127.0.0.1:8080",
                args.addr
            )
        })?
        .next()
        .with_context(|| format!("--addr {:?} resolves to nothing", args.addr))?;
    if addr.ip().is_unspecified() {
        addr.set_ip(if addr.is_ipv4() {
            std::net::Ipv4Addr::LOCALHOST.into()
        } else {
            std::net::Ipv6Addr::LOCALHOST.into()
        });
    }
    let timeout = Duration::from_secs_f64(args.timeout_s.clamp(0.1, 600.0));
    let mut s = TcpStream::connect_timeout(&addr, timeout)
        .with_context(|| format!("cannot connect to {addr}"))?;
    s.set_read_timeout(Some(timeout))?;
    s.set_write_timeout(Some(timeout))?;
    write!(
        s,
        "GET /healthz HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nUser-Agent: radiant-healthcheck\r\n\r\n"
    )
    .context("cannot send the request")?;
    let mut head = Vec::new();
    s.take(64 * 1024)
        .read_to_end(&mut head)
        .context("no answer")?;
    let text = String::from_utf8_lossy(&head);
    let status = text.lines().next().unwrap_or("");
    let code = status.split_whitespace().nth(1).unwrap_or("");
    if code != "200" {
        anyhow::bail!("unhealthy: {addr}/healthz answered {status:?}");
    }
    println!("healthy: {addr}");
    Ok(())
}
