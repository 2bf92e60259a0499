//! The job API under hostile clients (issue: an API that could be exhausted without a token):
//! unauthenticated clients get 401 before a byte of their body is read, bodies over the limit get
//! 413, slow headers and idle sockets are closed after the header deadline, a slow body gets 408,
//! the process's memory stays bounded and `/healthz` answers throughout.

mod common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

const TOKEN: &str = "hostile-token-0123456789";

fn rss_kib(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap()
}

fn connect(port: u16) -> TcpStream {
    let s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(15))).unwrap();
    s.set_write_timeout(Some(Duration::from_secs(15))).unwrap();
    s
}

fn status_of(response: &[u8]) -> Option<u16> {
    std::str::from_utf8(response).ok()?.split(' ').nth(1)?.parse().ok()
}

/// Reads until the server closes the socket (or the read deadline passes); what it sent.
fn read_to_close(s: &mut TcpStream) -> (Vec<u8>, bool) {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match s.read(&mut buf) {
            Ok(0) => return (out, true),
            Ok(n) => out.extend_from_slice(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => return (out, true),
            Err(_) => return (out, false),
        }
    }
}

fn healthz_latency(port: u16) -> Duration {
    let start = Instant::now();
    let (status, body) = http(port, "GET", "/healthz", None, None).expect("the API answers /healthz");
    assert!(status == 200 || status == 503, "{status} {body}");
    start.elapsed()
}

#[test]
fn hostile_clients_cannot_exhaust_the_api() {
    let tmp = tempfile::tempdir().unwrap();
    let port = free_port();
    std::fs::create_dir_all(tmp.path().join("inputs")).unwrap();
    let mut api = Process::new(
        Command::new(exe())
            .args(["api", "--listen", &format!("127.0.0.1:{port}"), "--amqp", BROKER])
            .args(["--queue-prefix", &unique_prefix("hostile")])
            .arg("--state")
            .arg(tmp.path().join("state"))
            .arg("--dataset")
            .arg(tmp.path().join("dataset"))
            .arg("--input-root")
            .arg(tmp.path().join("inputs"))
            .args(["--header-timeout-secs", "1", "--request-timeout-secs", "2"])
            .args(["--max-body-bytes", "65536", "--max-connections", "2000"])
            .env("IMAGINARIUM_API_TOKEN", TOKEN)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(tmp.path().join("api.log")).unwrap())
            .spawn()
            .unwrap(),
    );
    wait_for(60, "the API to answer", || {
        http(port, "GET", "/healthz", None, None).is_some()
    });
    let rss_before = rss_kib(api.id());

    // 400 unauthenticated clients announcing 2 MB bodies: each is answered 401 from its headers
    // alone, and whatever it pushes after is never buffered.
    let body = vec![b'x'; 2_000_000];
    std::thread::scope(|scope| {
        for _ in 0..8 {
            scope.spawn(|| {
                for _ in 0..50 {
                    let mut s = connect(port);
                    let head = "POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 2000000\r\n\r\n";
                    s.write_all(head.as_bytes()).unwrap();
                    let mut first = [0u8; 512];
                    let n = s.read(&mut first).unwrap();
                    assert_eq!(status_of(&first[..n]), Some(401), "{}", String::from_utf8_lossy(&first[..n]));
                    assert!(String::from_utf8_lossy(&first[..n]).contains("application/problem+json"));
                    let _ = s.write_all(&body);
                }
            });
        }
    });
    let rss_after = rss_kib(api.id());
    assert!(
        rss_after < rss_before + 64 * 1024,
        "RSS grew from {rss_before} KiB to {rss_after} KiB under unauthenticated bodies"
    );

    // An authenticated body over the limit: 413, as a problem document.
    let mut s = connect(port);
    let over = vec![b' '; 65_537];
    let head = format!(
        "POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {TOKEN}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
        over.len()
    );
    s.write_all(head.as_bytes()).unwrap();
    s.write_all(&over).unwrap();
    let (response, _) = read_to_close(&mut s);
    assert_eq!(
        status_of(&response),
        Some(413),
        "{}",
        String::from_utf8_lossy(&response)
    );

    // 300 clients that send half their headers, 300 that send nothing, one slow authenticated
    // body; /healthz answers quickly all along.
    let started = Instant::now();
    let mut slow_headers: Vec<TcpStream> = (0..300)
        .map(|_| {
            let mut s = connect(port);
            s.write_all(b"POST /v1/jobs HTTP/1.1\r\nHost: x\r\n").unwrap();
            s
        })
        .collect();
    let mut idle: Vec<TcpStream> = (0..300).map(|_| connect(port)).collect();
    let mut slow_body = connect(port);
    let head = format!(
        "POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {TOKEN}\r\nContent-Type: application/json\r\nContent-Length: 1000\r\n\r\n{{\"jobs\": ["
    );
    slow_body.write_all(head.as_bytes()).unwrap();
    for _ in 0..5 {
        let latency = healthz_latency(port);
        assert!(
            latency < Duration::from_secs(1),
            "/healthz took {latency:?} with 600 idle sockets open"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let (response, _) = read_to_close(&mut slow_body);
    assert_eq!(
        status_of(&response),
        Some(408),
        "{}",
        String::from_utf8_lossy(&response)
    );
    for (what, sockets) in [("half-sent headers", &mut slow_headers), ("idle", &mut idle)] {
        for s in sockets.iter_mut() {
            let (_, closed) = read_to_close(s);
            assert!(
                closed,
                "a socket with {what} is still open after {:?}",
                started.elapsed()
            );
        }
    }
    assert!(
        started.elapsed() < Duration::from_secs(10),
        "slow sockets were closed only after {:?}",
        started.elapsed()
    );
    assert!(healthz_latency(port) < Duration::from_secs(1));
    api.kill();
}

#[test]
fn a_whitespace_token_is_refused_at_start() {
    let out = Command::new(exe())
        .args(["api", "--listen", "127.0.0.1:0", "--amqp", BROKER])
        .env("IMAGINARIUM_API_TOKEN", " ".repeat(16))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("none of them whitespace"), "{err}");
}
