//! Fair scheduling on one node: a quick study never waits behind long ones. The quick
//! lane (`--quick-slots`, one by default) is a compute slot and a coordinator that take
//! only studies of at most 64 simulations, on threads of their own; a study that turns
//! out to run longer there is moved to the normal slots.

use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::helpers::{Options, TestServer};

/// A sweep of 101 SCM runs of 600 s at a 1-µs step: hours of work.
fn hour_long_sweep() -> Value {
    json!({"kind":"sweep","model":"scm","speeds_mph":{"from":5,"to":25,"step":0.2},
        "duration_s":600,"solver":{"step_s":1e-6}})
}

fn one_second_simulate() -> Value {
    json!({"kind":"simulate","speed_mph":15,"duration_s":1})
}

async fn cancel(s: &TestServer, id: &str) {
    s.req(reqwest::Method::POST, &format!("/v1/studies/{id}/cancel"))
        .send()
        .await
        .expect("cancel");
}

/// Wait until every normal compute slot runs a chunk of one of `ids`.
async fn slots_busy(s: &TestServer, ids: &[String], slots: usize) {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let mut running = 0;
        for id in ids {
            let c = s.get_json(&format!("/v1/studies/{id}/chunks")).await;
            running += c["chunks"]
                .as_array()
                .map_or(0, |a| a.iter().filter(|c| c["status"] == "running").count());
        }
        if running >= slots {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "the long studies never took the slots"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_one_second_simulate_behind_two_hour_long_sweeps_finishes_within_two_seconds() {
    let s = TestServer::spawn().await; // 2 workers, 1 quick slot
    let long = vec![
        s.submit_ok(&hour_long_sweep()).await,
        s.submit_ok(&hour_long_sweep()).await,
    ];
    slots_busy(&s, &long, 2).await;
    let t0 = Instant::now();
    let id = s.submit_ok(&one_second_simulate()).await;
    let st = s.wait_terminal(&id, Duration::from_secs(10)).await;
    let took = t0.elapsed();
    assert_eq!(st["status"], "succeeded", "{st}");
    assert!(
        took < Duration::from_secs(2),
        "the quick study took {took:?}"
    );
    for l in &long {
        assert_eq!(s.study(l).await["status"], "running");
        cancel(&s, l).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_long_study_that_looks_quick_is_moved_off_the_quick_lane() {
    let s = TestServer::spawn_with(Options {
        workers: Some(1),
        ..Default::default()
    })
    .await;
    let sweep = s.submit_ok(&hour_long_sweep()).await;
    slots_busy(&s, std::slice::from_ref(&sweep), 1).await;
    // One simulation (so quick by its size) that runs for minutes.
    let impostor = s
        .submit_ok(
            &json!({"kind":"simulate","model":"scm","speed_mph":15,"duration_s":600,
            "solver":{"step_s":1e-6,"output_step_s":1}}),
        )
        .await;
    // Within about a second on the quick lane it is given back, not counted as an
    // attempt, and waits for a normal slot.
    let st = s
        .wait_for(&impostor, Duration::from_secs(10), |st| {
            st["status"] == "queued" && st["attempts"] == 0
        })
        .await;
    assert_eq!(st["progress"]["done"], 0);
    // The chunk row follows its study within the same demotion; poll briefly rather than
    // race the coordinator's bookkeeping.
    let mut c = Value::Null;
    for _ in 0..50 {
        c = s.get_json(&format!("/v1/studies/{impostor}/chunks")).await;
        if c["chunks"][0]["status"] == "queued" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(c["chunks"][0]["status"], "queued", "{c}");
    assert_eq!(c["chunks"][0]["attempts"], 0, "{c}");
    assert!(s.log().contains("moved to the normal lane"));
    // The lane is free again for a really quick study.
    let t0 = Instant::now();
    let id = s.submit_ok(&one_second_simulate()).await;
    assert_eq!(
        s.wait_terminal(&id, Duration::from_secs(10)).await["status"],
        "succeeded"
    );
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    cancel(&s, &sweep).await;
    cancel(&s, &impostor).await;
}
