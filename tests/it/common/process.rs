//! The `radiant` binary as a child process: a command with the caller's
//! radiant environment cleared, a guard that kills the child when dropped
//! (a failed assertion included), and `serve` started on a free port.

use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdout, Command, Stdio};

/// The environment variables `radiant serve` reads: cleared, so a developer's
/// shell cannot change what a test sees.
const ENV: [&str; 6] = [
    "RADIANT_TOKEN",
    "RADIANT_TOKEN_FILE",
    "RADIANT_AUTH",
    "RADIANT_CORS_ORIGINS",
    "RADIANT_ADDR",
    "RADIANT_DATA_DIR",
];

/// `radiant` with a clean environment and warnings-only logs.
pub fn radiant() -> Command {
    radiant_at(std::path::Path::new(env!("CARGO_BIN_EXE_radiant")))
}

/// The same, for a copy of the binary at `path`.
pub fn radiant_at(path: &std::path::Path) -> Command {
    let mut c = Command::new(path);
    for v in ENV {
        c.env_remove(v);
    }
    c.env("RUST_LOG", "radiant=warn");
    c
}

/// Kills the child process when dropped.
pub struct Reap(pub Child);

impl Drop for Reap {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A running `radiant serve` and the base URL it printed
/// (`http://127.0.0.1:PORT`).
pub struct Serve {
    pub child: Reap,
    pub base: String,
    /// The rest of its stdout, after the "listening on" line.
    pub stdout: BufReader<ChildStdout>,
}

/// Starts `cmd` (a `radiant serve … --addr 127.0.0.1:0 …` command) and waits
/// for its first line, "radiant: listening on URL".
pub fn serve(mut cmd: Command) -> Serve {
    let mut child = cmd
        .stdout(Stdio::piped())
        .spawn()
        .expect("radiant serve starts");
    let mut stdout = BufReader::new(child.stdout.take().expect("piped stdout"));
    let child = Reap(child);
    let mut line = String::new();
    stdout.read_line(&mut line).unwrap();
    let base = line
        .trim()
        .strip_prefix("radiant: listening on ")
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .to_string();
    Serve {
        child,
        base,
        stdout,
    }
}

/// `radiant serve --database URL` on a free port, with a data folder of
/// its own; `extra` flags after.
pub fn serve_farm(url: &str, data_dir: &std::path::Path, extra: &[&str]) -> Serve {
    let mut cmd = radiant();
    cmd.args([
        "serve",
        "--addr",
        "127.0.0.1:0",
        "--frame-interval-ms",
        "50",
        "--database",
        url,
        "--data-dir",
    ])
    .arg(data_dir)
    .args(extra)
    .stderr(Stdio::inherit());
    serve(cmd)
}

/// `radiant worker --database URL --name NAME` with `extra` flags, started
/// once it says so on stdout.
pub fn worker(url: &str, name: &str, extra: &[&str]) -> Reap {
    let mut child = radiant()
        .args(["worker", "--database", url, "--name", name])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("radiant worker starts");
    let mut out = BufReader::new(child.stdout.take().expect("piped stdout"));
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert!(line.contains("started"), "unexpected first line {line:?}");
    Reap(child)
}
