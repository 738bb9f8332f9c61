//! Hostile clients: slow and idle connections are closed on their own timeouts, a crowd
//! of them cannot lock a new client out (even past the open-file limit), and one client
//! cannot hold more event streams than its share.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use serde_json::json;

use crate::helpers::{Options, TestServer};

/// A raw connection to the server, its reads timing out after `timeout`.
fn connect(s: &TestServer, timeout: Duration) -> TcpStream {
    let addr = s.base.trim_start_matches("http://");
    let c = TcpStream::connect(addr).expect("connect");
    c.set_read_timeout(Some(timeout)).expect("timeout");
    c
}

/// True when the server has closed `c` (EOF or reset), after reading what it sent.
fn closed(c: &mut TcpStream) -> (bool, String) {
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match c.read(&mut buf) {
            Ok(0) => return (true, String::from_utf8_lossy(&got).into_owned()),
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return (false, String::from_utf8_lossy(&got).into_owned())
            }
            Err(_) => return (true, String::from_utf8_lossy(&got).into_owned()),
        }
    }
}

/// `GET /healthz` on a new connection answers 200 within a second.
async fn healthz_answers(s: &TestServer) -> Result<(), String> {
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(0)
        .timeout(Duration::from_secs(1))
        .build()
        .map_err(|e| e.to_string())?;
    let r = client
        .get(s.url("/healthz"))
        .send()
        .await
        .map_err(|e| e.to_string())?;
    if r.status() == 200 {
        Ok(())
    } else {
        Err(format!("status {}", r.status()))
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slowloris_clients_are_cut_off_and_healthz_answers_throughout() {
    // As in the field report: the process may open only 256 files (prlimit), and 300
    // slow connections arrive. The connection cap is fitted under the limit, so the
    // server never runs out of descriptors, and a new connection closes the oldest
    // idle or slow one.
    let s = TestServer::spawn_with(Options {
        wrapper: vec!["prlimit".into(), "--nofile=256:256".into(), "--".into()],
        extra: [
            "--header-timeout-s",
            "1",
            "--keep-alive-s",
            "1.5",
            "--body-timeout-s",
            "2",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        ..Default::default()
    })
    .await;
    let t0 = Instant::now();
    let mut partial = Vec::new();
    let mut idle = Vec::new();
    let mut slow_body = Vec::new();
    for i in 0..300 {
        let mut c = connect(&s, Duration::from_millis(10));
        match i % 3 {
            0 => {
                let _ = c.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: ");
                partial.push(c);
            }
            1 => idle.push(c),
            _ => {
                let _ = c.write_all(
                    b"POST /v1/studies HTTP/1.1\r\nHost: x\r\ncontent-type: application/json\r\ncontent-length: 1000\r\n\r\n{\"kind\":",
                );
                slow_body.push(c);
            }
        }
        if i % 50 == 0 {
            healthz_answers(&s)
                .await
                .unwrap_or_else(|e| panic!("/healthz failed with {i} slow clients: {e}"));
        }
    }
    // Keep the slow ones trickling for 4 s while a new client checks /healthz every
    // 200 ms.
    let mut checks = 0;
    while t0.elapsed() < Duration::from_secs(5) {
        for c in partial.iter_mut().chain(slow_body.iter_mut()) {
            let _ = c.write_all(b"a");
        }
        healthz_answers(&s)
            .await
            .unwrap_or_else(|e| panic!("/healthz failed after {:?}: {e}", t0.elapsed()));
        checks += 1;
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert!(checks >= 10);
    // Every slow connection is closed by now: partial heads after the header timeout,
    // idle ones after the keep-alive timeout, slow bodies with a 408.
    let mut timed_out_bodies = 0;
    for c in partial.iter_mut().chain(idle.iter_mut()) {
        assert!(closed(c).0, "a slow or idle connection is still open");
    }
    for c in slow_body.iter_mut() {
        let (gone, text) = closed(c);
        assert!(gone, "a slow body is still open");
        if text.starts_with("HTTP/1.1 408") {
            timed_out_bodies += 1;
        }
    }
    // (Some slow bodies were closed to make room before their timeout.)
    assert!(timed_out_bodies > 0, "no slow body was answered 408");
    let log = s.log();
    assert!(
        log.contains("connection cap lowered"),
        "the cap was not fitted to the open-file limit"
    );
    assert!(
        !log.contains("Too many open files"),
        "ran out of descriptors"
    );
}

#[tokio::test]
async fn a_keep_alive_connection_is_reused_while_active_and_closed_when_idle() {
    let s = TestServer::spawn_with(Options {
        extra: vec!["--keep-alive-s".into(), "1".into()],
        ..Default::default()
    })
    .await;
    let mut c = connect(&s, Duration::from_millis(300));
    for _ in 0..3 {
        c.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            .unwrap();
        let (gone, text) = closed(&mut c);
        assert!(!gone && text.starts_with("HTTP/1.1 200"), "{text}");
        std::thread::sleep(Duration::from_millis(500));
    }
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        closed(&mut c).0,
        "an idle keep-alive connection stayed open"
    );
}

#[tokio::test]
async fn one_client_holds_at_most_its_share_of_event_streams() {
    let s = TestServer::spawn_with(Options {
        extra: vec!["--max-streams-per-client".into(), "3".into()],
        ..Default::default()
    })
    .await;
    let id = s
        .submit_ok(&json!({"kind":"sweep","model":"scm","speeds_mph":{"from":5,"to":25,"step":0.2},"duration_s":600,"solver":{"step_s":1e-5}}))
        .await;
    let open = || async { s.get(&format!("/v1/studies/{id}/events")).await };
    let mut streams = Vec::new();
    for _ in 0..3 {
        let r = open().await;
        assert_eq!(r.status(), 200);
        streams.push(r);
    }
    let r = open().await;
    assert_eq!(r.status(), 429);
    assert!(r.headers().contains_key("retry-after"));
    let p: serde_json::Value = r.json().await.unwrap();
    assert!(
        p["type"].as_str().unwrap().ends_with("too-many-streams"),
        "{p}"
    );
    // Closing one gives its slot back (the server notices at the stream's next
    // keep-alive comment, every 5 s).
    drop(streams.pop());
    let deadline = Instant::now() + Duration::from_secs(12);
    loop {
        let r = open().await;
        if r.status() == 200 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the closed stream's slot never came back"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    s.req(reqwest::Method::POST, &format!("/v1/studies/{id}/cancel"))
        .send()
        .await
        .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_stops_reading_a_large_result_is_cut_off_and_frees_its_read_slot() {
    let s = TestServer::spawn_with(Options {
        extra: ["--keep-alive-s", "1", "--heavy-reads", "1"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        ..Default::default()
    })
    .await;
    // About 26 MB of JSON: far more than the socket buffers hold.
    let id = s
        .submit_ok(&json!({"kind":"simulate","speed_mph":15,"duration_s":600,"solver":{"output_step_s":0.005}}))
        .await;
    s.wait_terminal(&id, Duration::from_secs(60)).await;
    let mut stalled = connect(&s, Duration::from_millis(10));
    stalled
        .write_all(format!("GET /v1/studies/{id}/result HTTP/1.1\r\nHost: x\r\n\r\n").as_bytes())
        .unwrap();
    // It holds the only heavy-read slot until the server gives up on it.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let t0 = Instant::now();
    let r = s.get(&format!("/v1/studies/{id}/result")).await;
    assert_eq!(r.status(), 200);
    assert!(r.bytes().await.unwrap().len() > 10_000_000);
    // It waited for the slot (the stalled client had it) and got it once the server
    // cut that client off, a keep-alive timeout after its socket filled up.
    let waited = t0.elapsed();
    assert!(
        waited > Duration::from_millis(500) && waited < Duration::from_secs(10),
        "waited {waited:?} for the read slot"
    );
    assert!(
        closed(&mut stalled).0,
        "the stalled client is still connected"
    );
}
