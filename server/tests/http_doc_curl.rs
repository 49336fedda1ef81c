//! The curl session of docs/http.md ("A curl session"), run as written against the real binary on a free port.

use std::io::Read;
use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const DOC: &str = include_str!("../../docs/http.md");

/// The `sh` code blocks of the section `## A curl session`.
fn session_blocks() -> Vec<String> {
    let start = DOC
        .find("\n## A curl session")
        .expect("docs/http.md has a section `## A curl session`");
    let rest = &DOC[start + 1..];
    let end = rest[3..].find("\n## ").map(|i| i + 3).unwrap_or(rest.len());
    let section = &rest[..end];
    let mut blocks = Vec::new();
    let mut lines = section.lines();
    while let Some(line) = lines.next() {
        if line.trim() == "```sh" {
            let body: Vec<&str> = lines.by_ref().take_while(|l| l.trim() != "```").collect();
            blocks.push(body.join("\n"));
        }
    }
    blocks
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn wait_healthy(port: u16) {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(20) {
        if std::net::TcpStream::connect(("127.0.0.1", port)).is_ok() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("the server did not come up on port {port}");
}

#[test]
fn the_documented_curl_session_runs_as_written() {
    let blocks = session_blocks();
    assert!(blocks.len() >= 2, "a start block and a session block");
    // The start command, run with the binary cargo built for this test.
    let start = blocks[0].trim();
    let prefix = "cargo run --release -p artisynth-server";
    assert!(start.starts_with(prefix), "start block: {start}");
    let extra: Vec<&str> = start[prefix.len()..]
        .trim()
        .trim_start_matches("--")
        .split_whitespace()
        .collect();
    let port = free_port();
    let mut server = Command::new(env!("CARGO_BIN_EXE_artisynth-server"))
        .args(&extra)
        .env("ARTISYNTH_BIND", format!("127.0.0.1:{port}"))
        .env_remove("ARTISYNTH_TOKEN")
        .env_remove("ARTISYNTH_MAX_ENVS")
        .env_remove("ARTISYNTH_IDLE_TIMEOUT")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the server");
    wait_healthy(port);

    // The session, with its PORT line pointing at this server and every curl failing on an
    // HTTP error (so each command is checked).
    let session = blocks[1..].join("\n");
    assert!(session.contains("PORT=8080"), "the session sets PORT=8080");
    let script = format!(
        "set -euo pipefail\ncurl() {{ command curl --fail-with-body \"$@\"; }}\n{}\n",
        session.replace("PORT=8080", &format!("PORT={port}"))
    );
    let out = Command::new("bash")
        .arg("-c")
        .arg(&script)
        .output()
        .expect("run bash");

    // Stop the server the way an operator does (SIGTERM): it shuts down cleanly.
    let _ = Command::new("kill")
        .args(["-TERM", &server.id().to_string()])
        .status();
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Ok(Some(s)) = server.try_wait() {
            break Some(s);
        }
        if Instant::now() > deadline {
            let _ = server.kill();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut log = String::new();
    if let Some(mut e) = server.stderr.take() {
        let _ = e.read_to_string(&mut log);
    }

    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the session failed\n--- stdout\n{stdout}\n--- stderr\n{}\n--- server\n{log}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("\"status\":\"ok\""), "{stdout}");
    assert!(stdout.contains("\"shape\":[210]"), "{stdout}");
    assert!(stdout.contains("\"observation\""), "{stdout}");
    assert!(stdout.contains("\"observations\""), "{stdout}");
    assert!(
        stdout.contains("204\n# HELP"),
        "DELETE answers 204: {stdout}"
    );
    assert!(stdout.contains("artisynth_env_steps_total 4"), "{stdout}");
    assert!(
        status.is_some_and(|s| s.success()),
        "graceful shutdown on SIGTERM: {status:?}\n{log}"
    );
    assert!(log.contains("SIGTERM"), "{log}");
}
