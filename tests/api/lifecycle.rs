use std::time::Duration;

use reqwest::Method;
use serde_json::{json, Value};

use crate::helpers::{quick_spec, TestServer};

async fn lifecycle(spec: Value, table_column: Option<&str>) {
    let s = TestServer::spawn().await;
    let kind = spec["kind"].as_str().unwrap().to_string();
    let r = s.submit(&spec).await;
    assert_eq!(r.status(), 202);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    let body: Value = r.json().await.unwrap();
    let id = body["id"].as_str().unwrap().to_string();
    assert_eq!(location, format!("/v1/studies/{id}"));
    assert_eq!(body["links"]["self"], location);
    assert!(matches!(
        body["status"].as_str(),
        Some("queued" | "running")
    ));

    let done = s.wait_terminal(&id, Duration::from_secs(60)).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["kind"], kind.as_str());
    assert_eq!(done["attempts"], 1);
    assert_eq!(done["progress"]["done"], done["progress"]["total"]);
    assert!(done["progress"]["total"].as_u64().unwrap() >= 1);
    assert!(done["created_at"].is_string());
    assert!(done["started_at"].is_string());
    assert!(done["finished_at"].is_string());
    assert!(done["error"].is_null());
    assert_eq!(done["spec"], spec);

    let result = s.get_json(&format!("/v1/studies/{id}/result")).await;
    assert_eq!(result["kind"], kind.as_str());

    let csv = s.get(&format!("/v1/studies/{id}/result?format=csv")).await;
    let Some(table_column) = table_column else {
        // A result without a table: 406 with a problem.
        assert_eq!(csv.status(), 406);
        let p: Value = csv.json().await.unwrap();
        assert!(p["type"].as_str().unwrap().ends_with("no-table"), "{p}");
        return;
    };
    assert_eq!(csv.status(), 200);
    assert!(csv.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/csv"));
    let text = csv.text().await.unwrap();
    let header = text.lines().next().unwrap();
    assert!(header.contains(table_column), "{kind}: {header}");
    assert!(text.lines().count() >= 2);

    let csv2 = s
        .req(Method::GET, &format!("/v1/studies/{id}/result"))
        .header("accept", "text/csv")
        .send()
        .await
        .unwrap();
    assert_eq!(csv2.status(), 200);
    assert_eq!(csv2.text().await.unwrap(), text);

    let list = s.get_json(&format!("/v1/studies?kind={kind}")).await;
    assert_eq!(list["items"][0]["id"], id.as_str());
}

#[tokio::test]
async fn a_simulate_study_runs_to_completion() {
    lifecycle(quick_spec(), Some("t")).await;
}

#[tokio::test]
async fn a_sweep_study_runs_to_completion() {
    lifecycle(
        json!({"kind":"sweep","model":"mcm","speeds_mph":{"from":14,"to":16,"step":1},"duration_s":1}),
        Some("speed_mph"),
    )
    .await;
}

#[tokio::test]
async fn a_sensitivity_study_runs_to_completion() {
    lifecycle(
        json!({"kind":"sensitivity","model":"mcm","speeds_mph":{"from":14,"to":16,"step":1},
               "duration_s":1,"parameters":{"k":[40000,50000]}}),
        Some("parameter"),
    )
    .await;
}

#[tokio::test]
async fn an_optimize_study_runs_to_completion() {
    lifecycle(
        json!({"kind":"optimize","model":"mcm","speeds_mph":{"from":14,"to":16,"step":1},
               "duration_s":1,"design":{"k":[30000,50000]},"max_evaluations":4}),
        Some("objective"),
    )
    .await;
}

#[tokio::test]
async fn a_stochastic_study_runs_to_completion() {
    // One speed: the response PSD, one row per frequency.
    lifecycle(
        json!({"kind":"stochastic","speed_mph":17}),
        Some("frequency_hz"),
    )
    .await;
}

#[tokio::test]
async fn a_fleet_study_runs_to_completion() {
    // Issue 17: a kind added as one module and one registration line runs through the
    // service like the others (queue, workers, CSV with nested quantiles as columns).
    lifecycle(
        json!({"kind":"fleet","model":"mcm","speeds_mph":{"from":14,"to":15,"step":1},
               "duration_s":2,"uncertain":{"k":{"dist":"normal","sd":4000}},"samples":3}),
        Some("roll_p2p_quantiles_deg.p50"),
    )
    .await;
}

#[tokio::test]
async fn a_steady_state_sweep_csv_has_both_branches() {
    // Issue 16: the worst case is often on the down branch, so the table has both.
    let s = TestServer::spawn().await;
    let id = s
        .submit_ok(&json!({"kind":"sweep","model":"scm","mode":"steady_state",
                       "speeds_mph":{"from":14,"to":15,"step":1},"duration_s":2}))
        .await;
    let done = s.wait_terminal(&id, Duration::from_secs(120)).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let text = s
        .get(&format!("/v1/studies/{id}/result?format=csv"))
        .await
        .text()
        .await
        .unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("branch,speed_mph,"), "{header}");
    assert!(
        header.contains("numerics.converged"),
        "nested fields as dotted columns: {header}"
    );
    let branches: Vec<&str> = lines.map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(branches, ["up", "up", "down", "down"], "{text}");
}

#[tokio::test]
async fn a_morris_only_sensitivity_csv_lists_its_effects() {
    // Issue 16 bug 3: this was a 1-byte body.
    lifecycle(
        json!({"kind":"sensitivity","model":"mcm","speeds_mph":{"from":14,"to":15,"step":1},
               "duration_s":1,"morris":{"ranges":{"k":[30000,60000],"f_t":[6000,13000]},
               "trajectories":2,"levels":4,"seed":1}}),
        Some("mu_star"),
    )
    .await;
}

#[tokio::test]
async fn a_stochastic_optimize_study_runs_to_completion() {
    lifecycle(
        json!({"kind":"stochastic_optimize","speed_mph":17,"max_evaluations":4}),
        Some("objective"),
    )
    .await;
}

#[tokio::test]
async fn a_monte_carlo_study_runs_to_completion() {
    lifecycle(
        json!({"kind":"monte_carlo","speed_mph":15,"realizations":2,"duration_s":10,
               "discard_s":2,"segment_s":4,"seed":11}),
        None,
    )
    .await;
}

#[tokio::test]
async fn a_result_is_409_until_the_study_succeeds_and_404_for_unknown_ids() {
    let s = TestServer::spawn_with(crate::helpers::Options {
        workers: Some(1),
        // No quick lane: the quick study has to wait behind the long one.
        extra: vec!["--quick-slots".into(), "0".into()],
        ..Default::default()
    })
    .await;
    let long = s.submit_ok(&crate::helpers::long_spec()).await;
    let queued = s.submit_ok(&quick_spec()).await;
    let r = s.get(&format!("/v1/studies/{queued}/result")).await;
    assert_eq!(r.status(), 409);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let p: Value = r.json().await.unwrap();
    assert!(p["detail"].as_str().unwrap().contains("queued"), "{p}");
    assert_eq!(p["study_status"], "queued");
    for path in [
        "/v1/studies/00000000-0000-0000-0000-000000000000".to_string(),
        "/v1/studies/not-a-uuid".to_string(),
        "/v1/studies/00000000-0000-0000-0000-000000000000/result".to_string(),
        "/v1/studies/00000000-0000-0000-0000-000000000000/events".to_string(),
        "/v1/studies/00000000-0000-0000-0000-000000000000/chunks".to_string(),
        "/v1/studies/not-a-uuid/chunks".to_string(),
    ] {
        let r = s.get(&path).await;
        assert_eq!(r.status(), 404, "{path}");
        let p: Value = r.json().await.unwrap();
        assert_eq!(p["status"], 404);
        assert!(p["type"].as_str().unwrap().ends_with("study-not-found"));
    }
    let r = s
        .req(
            Method::POST,
            "/v1/studies/00000000-0000-0000-0000-000000000000/cancel",
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
    s.req(Method::POST, &format!("/v1/studies/{long}/cancel"))
        .send()
        .await
        .unwrap();
}

#[tokio::test]
async fn events_stream_progress_and_state_changes_until_terminal() {
    let s = TestServer::spawn().await;
    let id = s
        .submit_ok(&json!({"kind":"sweep","model":"scm","speeds_mph":{"from":10,"to":20,"step":0.5},"duration_s":5}))
        .await;
    let r = s.get(&format!("/v1/studies/{id}/events")).await;
    assert_eq!(r.status(), 200);
    assert!(r.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/event-stream"));
    // The stream ends by itself after the terminal state.
    let text = tokio::time::timeout(Duration::from_secs(60), r.text())
        .await
        .expect("stream ended")
        .unwrap();
    let mut events = Vec::new();
    let mut name = String::new();
    for line in text.lines() {
        if let Some(n) = line.strip_prefix("event: ") {
            name = n.to_string();
        } else if let Some(d) = line.strip_prefix("data: ") {
            events.push((name.clone(), serde_json::from_str::<Value>(d).unwrap()));
        }
    }
    let states: Vec<&str> = events
        .iter()
        .filter(|(n, _)| n == "state")
        .map(|(_, d)| d["status"].as_str().unwrap())
        .collect();
    assert_eq!(states.last(), Some(&"succeeded"), "{text}");
    assert!(
        states.contains(&"running") || states[0] != "queued",
        "{text}"
    );
    let last = &events.last().unwrap().1;
    assert_eq!(last["progress"]["done"], last["progress"]["total"]);
    // A stream on a finished study yields its state once and ends.
    let again = s
        .get(&format!("/v1/studies/{id}/events"))
        .await
        .text()
        .await
        .unwrap();
    assert!(again.contains("succeeded"));
}

#[tokio::test]
async fn an_idempotency_key_returns_the_same_study_on_retry() {
    let s = TestServer::spawn().await;
    let post = |key: &'static str, spec: Value| {
        s.req(Method::POST, "/v1/studies")
            .header("idempotency-key", key)
            .json(&spec)
            .send()
    };
    let a = post("key-1", quick_spec()).await.unwrap();
    assert_eq!(a.status(), 202);
    let a: Value = a.json().await.unwrap();
    let b = post("key-1", quick_spec()).await.unwrap();
    assert_eq!(b.status(), 202);
    assert_eq!(b.headers()["idempotent-replayed"], "true");
    let b: Value = b.json().await.unwrap();
    assert_eq!(a["id"], b["id"]);
    let c: Value = post("key-2", quick_spec())
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_ne!(a["id"], c["id"]);
    let mut other = quick_spec();
    other["speed_mph"] = json!(16);
    let d = post("key-1", other).await.unwrap();
    assert_eq!(d.status(), 422);
    let p: Value = d.json().await.unwrap();
    assert_eq!(p["errors"][0]["field"], "Idempotency-Key");
    let list = s.get_json("/v1/studies").await;
    assert_eq!(list["items"].as_array().unwrap().len(), 2);
}

#[tokio::test]
async fn the_list_filters_and_pages_newest_first() {
    let s = TestServer::spawn().await;
    let mut ids = Vec::new();
    for _ in 0..7 {
        ids.push(s.submit_ok(&quick_spec()).await);
    }
    for id in &ids {
        s.wait_terminal(id, Duration::from_secs(30)).await;
    }
    let mut seen = Vec::new();
    let mut path = "/v1/studies?limit=3&status=succeeded&kind=simulate".to_string();
    loop {
        let page = s.get_json(&path).await;
        let items = page["items"].as_array().unwrap();
        assert!(items.len() <= 3);
        assert!(items
            .iter()
            .all(|i| i["status"] == "succeeded" && i.get("spec").is_none()));
        seen.extend(items.iter().map(|i| i["id"].as_str().unwrap().to_string()));
        match page["next_cursor"].as_str() {
            Some(c) => {
                path = format!("/v1/studies?limit=3&status=succeeded&kind=simulate&cursor={c}")
            }
            None => break,
        }
    }
    ids.reverse();
    assert_eq!(seen, ids);
    let none = s.get_json("/v1/studies?status=failed").await;
    assert_eq!(none["items"].as_array().unwrap().len(), 0);
    assert!(none["next_cursor"].is_null());
}

#[tokio::test]
async fn delete_removes_a_study_and_its_result() {
    let s = TestServer::spawn().await;
    let id = s.submit_ok(&quick_spec()).await;
    s.wait_terminal(&id, Duration::from_secs(30)).await;
    let r = s
        .req(Method::DELETE, &format!("/v1/studies/{id}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    assert_eq!(s.get(&format!("/v1/studies/{id}")).await.status(), 404);
    assert_eq!(
        s.get(&format!("/v1/studies/{id}/result")).await.status(),
        404
    );
    let r = s
        .req(Method::DELETE, &format!("/v1/studies/{id}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
}
