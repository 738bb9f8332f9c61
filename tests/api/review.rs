//! Issue 16: one event stream for every study, comparing studies (differences, key
//! numbers, verdicts, overlay plots) and self-contained HTML reports.

use std::time::Duration;

use serde_json::{json, Value};

use crate::helpers::{long_spec, quick_spec, TestServer};

fn sweep(c_t: f64, name: &str) -> Value {
    json!({"kind":"sweep","model":"scm","speeds_mph":{"from":10,"to":14,"step":1},
        "duration_s":3,"vehicle":{"c_t":c_t},"name":name})
}

/// Bug 1: the list needs one stream, not one per active study: `GET /v1/events` tells
/// the state of every active study at the start, then progress, new studies and their
/// end, each event naming its study.
#[tokio::test]
async fn one_event_stream_carries_every_study_new_ones_included() {
    let s = TestServer::spawn().await;
    let long = s.submit_ok(&long_spec()).await;
    s.wait_for(&long, Duration::from_secs(20), |v| v["status"] == "running")
        .await;
    let s2 = &s;
    let submitter = async move {
        tokio::time::sleep(Duration::from_millis(700)).await;
        s2.submit_ok(&quick_spec()).await
    };
    let reader = s.sse_until("/v1/events", Duration::from_secs(20), |evs| {
        // Until a second study has been seen ending.
        evs.iter()
            .filter(|(e, d)| e == "state" && d["status"] == "succeeded")
            .count()
            >= 1
            && evs.iter().any(|(e, _)| e == "progress")
    });
    let (events, quick) = tokio::join!(reader, submitter);
    let named = |id: &str| -> Vec<&(String, Value)> {
        events.iter().filter(|(_, d)| d["id"] == id).collect()
    };
    let first = named(&long);
    assert!(
        first
            .first()
            .is_some_and(|(e, d)| e == "state" && d["status"] == "running"),
        "the running study's state first: {events:?}"
    );
    assert!(
        first
            .iter()
            .any(|(e, d)| e == "progress" && d["done"].is_i64() && d["total"].is_i64()),
        "progress of the running study: {events:?}"
    );
    let q = named(&quick);
    assert!(
        q.iter()
            .any(|(e, d)| e == "state" && d["status"] == "queued")
            && q.iter()
                .any(|(e, d)| e == "state" && d["status"] == "succeeded"),
        "the new study, submitted after the stream opened, from queued to its end: {events:?}"
    );
    let r = s
        .req(reqwest::Method::POST, &format!("/v1/studies/{long}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    // Deleting is told too.
    let reader = s.sse_until("/v1/events", Duration::from_secs(10), |evs| {
        evs.iter().any(|(e, _)| e == "deleted")
    });
    let deleter = async {
        s.wait_terminal(&long, Duration::from_secs(20)).await;
        // The stream knows the study once it has been told about it: submit one more.
        let id = s.submit_ok(&quick_spec()).await;
        s.wait_terminal(&id, Duration::from_secs(20)).await;
        tokio::time::sleep(Duration::from_millis(2500)).await;
        let r = s
            .req(reqwest::Method::DELETE, &format!("/v1/studies/{id}"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 204);
        id
    };
    let (events, gone) = tokio::join!(reader, deleter);
    assert!(
        events
            .iter()
            .any(|(e, d)| e == "deleted" && d["id"] == gone.as_str()),
        "{events:?}"
    );
}

#[tokio::test]
async fn compare_names_the_differences_verdicts_and_overlays_two_sweeps() {
    let s = TestServer::spawn().await;
    let a = s.submit_ok(&sweep(200.0, "Baseline")).await;
    let b = s.submit_ok(&sweep(800.0, "Candidate")).await;
    for id in [&a, &b] {
        let st = s.wait_terminal(id, Duration::from_secs(60)).await;
        assert_eq!(st["status"], "succeeded", "{st}");
    }
    let c = s
        .get_json(&format!("/v1/compare?ids={},{}", &a[..8], &b[..8]))
        .await;
    assert_eq!(c["ids"], json!([a, b]));
    let diffs = c["differences"].as_array().unwrap();
    assert_eq!(
        diffs
            .iter()
            .map(|d| d["path"].as_str().unwrap())
            .collect::<Vec<_>>(),
        vec!["vehicle.c_t"],
        "only the damper differs: {diffs:?}"
    );
    assert_eq!(diffs[0]["values"], json!([200.0, 800.0]));
    for (st, name) in c["studies"]
        .as_array()
        .unwrap()
        .iter()
        .zip(["Baseline", "Candidate"])
    {
        assert_eq!(st["name"], name);
        // The effective inputs: every vehicle parameter, the track and the solver.
        assert!(
            st["inputs"]["vehicle"]["m_c"].is_number(),
            "{}",
            st["inputs"]
        );
        assert!(st["inputs"]["track"].is_object() && st["inputs"]["solver"].is_object());
        let labels: Vec<&str> = st["key_numbers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k["label"].as_str().unwrap())
            .collect();
        assert!(labels.contains(&"peak max |θc| [deg]"), "{labels:?}");
        assert!(st["criteria"]["ok"].is_boolean(), "{}", st["criteria"]);
        assert_eq!(st["numerics"]["ok"], true, "{}", st["numerics"]);
    }
    let plot = c["plots"][0]["url"].as_str().unwrap().to_string();
    assert!(plot.starts_with("/v1/compare/plots/sweep.svg?ids="));
    let r = s.get(&plot).await;
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "image/svg+xml");
    let svg = r.text().await.unwrap();
    assert!(svg.starts_with("<svg"), "{svg:.200}");
    // One series per study, each in its own colour (plotters' first two).
    for colour in ["#1F77B4", "#D62728"] {
        let series = svg
            .split("<polyline")
            .skip(1)
            .filter(|p| p[..p.find('>').unwrap_or(0)].contains(colour))
            .count();
        assert!(series >= 1, "no series in {colour}");
    }
    for label in [
        format!("Baseline ({})", &a[..8]),
        format!("Candidate ({})", &b[..8]),
    ] {
        assert!(svg.contains(&label), "legend names {label}");
    }
    std::fs::create_dir_all("target/artifacts/plots").ok();
    std::fs::write("target/artifacts/plots/compare-sweep.svg", &svg).ok();
    // The criteria overlays: each criterion's measure of both studies with its line.
    let names: Vec<&str> = c["plots"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, vec!["sweep", "roll_p2p", "wheel_load"]);
    for (i, text) in [
        (1, "criterion: 6 ° peak to peak"),
        (2, "criterion: 10 % of static"),
    ] {
        let url = c["plots"][i]["url"].as_str().unwrap();
        let svg = s.get(url).await.text().await.unwrap();
        assert!(svg.contains(text), "{url}: no {text:?}");
        assert!(svg.contains(&format!("Candidate ({})", &b[..8])), "{url}");
        let name = names[i];
        std::fs::write(format!("target/artifacts/plots/compare-{name}.svg"), &svg).ok();
    }

    // Errors name the parameter.
    for (q, status) in [
        (format!("/v1/compare?ids={a}"), 400),
        ("/v1/compare".to_string(), 400),
        (format!("/v1/compare?ids={a},{a}"), 400),
        (format!("/v1/compare?ids={a},ffffffff"), 404),
        (format!("/v1/compare/plots/rock_angle.svg?ids={a},{b}"), 400),
    ] {
        let r = s.get(&q).await;
        assert_eq!(r.status().as_u16(), status, "{q}");
        let p: Value = r.json().await.unwrap();
        assert!(p["type"]
            .as_str()
            .unwrap()
            .starts_with("https://rockstudy.dev/problems/"));
    }
}

/// No external reference of any kind: a report must open offline, from a file.
fn assert_self_contained(html: &str, what: &str) {
    for bad in [
        "http://", "https://", "src=\"/", "href=\"/", "url(", "@import",
    ] {
        assert!(!html.contains(bad), "{what} contains `{bad}`");
    }
    for (i, _) in html.match_indices("src=") {
        assert!(
            html[i..].starts_with("src=\"data:"),
            "{what}: a src that is not a data: URI"
        );
    }
}

#[tokio::test]
async fn reports_are_self_contained_html_with_plots_verdicts_inputs_and_spec() {
    let s = TestServer::spawn().await;
    let a = s.submit_ok(&sweep(200.0, "Baseline")).await;
    let b = s.submit_ok(&sweep(800.0, "Candidate")).await;
    let run = s
        .submit_ok(
            &json!({"kind":"simulate","model":"scm","speed_mph":15,"duration_s":3,"name":"Run"}),
        )
        .await;
    for id in [&a, &b, &run] {
        s.wait_terminal(id, Duration::from_secs(60)).await;
    }
    let r = s.get(&format!("/v1/studies/{}/report", &a[..8])).await;
    assert_eq!(r.status(), 200);
    assert!(r.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/html"));
    let cd = r.headers()["content-disposition"]
        .to_str()
        .unwrap()
        .to_string();
    assert!(
        cd.contains(&format!("Baseline-{}.report.html", &a[..8])),
        "{cd}"
    );
    let html = r.text().await.unwrap();
    std::fs::create_dir_all("target/artifacts").ok();
    std::fs::write("target/artifacts/report-study.html", &html).ok();
    assert_self_contained(&html, "study report");
    assert!(html.starts_with("<!doctype html>"));
    assert!(html.contains(&a), "the study id");
    assert!(html.contains(env!("CARGO_PKG_VERSION")), "the version");
    assert!(html.contains("@media print"), "print CSS");
    assert!(
        html.contains("data-plot=\"sweep\"") && html.contains("<svg"),
        "inline plot"
    );
    assert!(html.contains("<polyline"), "the plot's series");
    assert!(
        html.contains("criteria") && html.contains("numerics"),
        "verdicts"
    );
    assert!(html.contains("peak max |θc| [deg]"), "key numbers");
    assert!(html.contains("m_c"), "effective vehicle inputs");
    assert!(html.contains("Spec as submitted"), "the spec");

    let r = s.get(&format!("/v1/studies/{run}/report")).await;
    let html = r.text().await.unwrap();
    assert_self_contained(&html, "run report");
    assert!(html.contains("data-plot=\"rock_angle\""));

    let r = s.get(&format!("/v1/compare/report?ids={a},{b}")).await;
    assert_eq!(r.status(), 200);
    let html = r.text().await.unwrap();
    std::fs::write("target/artifacts/report-compare.html", &html).ok();
    assert_self_contained(&html, "compare report");
    assert!(html.contains("data-plot=\"compare-sweep\""), "the overlay");
    assert!(html.contains("vehicle.c_t"), "the difference");
    assert_eq!(html.matches("<section class=\"study\"").count(), 2);
}

/// A running optimization shows its best design so far (`progress.best`), on the study
/// and on its event stream: evaluations only grow, the objective only falls, and the
/// result's optimum is at least as good as anything shown before it.
#[tokio::test]
async fn a_running_optimization_shows_its_best_design_so_far() {
    let s = TestServer::spawn().await;
    let spec = json!({"kind":"optimize","model":"mcm","preset":"group1",
        "method":"pattern_search","speeds_mph":{"from":10,"to":20,"step":1},
        "duration_s":8,"max_evaluations":200,"starts":2,"tolerance":1e-6});
    let id = s.submit_ok(&spec).await;
    let mut seen: Vec<Value> = Vec::new();
    let deadline = std::time::Instant::now() + Duration::from_secs(240);
    let st = loop {
        let st = s.get_json(&format!("/v1/studies/{id}")).await;
        if st["status"] == "running" {
            let b = &st["progress"]["best"];
            if b.is_object() && seen.last() != Some(b) {
                seen.push(b.clone());
            }
        }
        if ["succeeded", "failed", "cancelled"].contains(&st["status"].as_str().unwrap()) {
            break st;
        }
        assert!(std::time::Instant::now() < deadline, "still {st}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(st["status"], "succeeded", "{st}");
    // ~350 evaluations over ~3 s: the lease renewals (every 250 ms) show several.
    assert!(seen.len() >= 2, "{} bests shown while it ran", seen.len());
    for w in seen.windows(2) {
        assert!(
            w[1]["evaluations"].as_u64() >= w[0]["evaluations"].as_u64(),
            "{seen:?}"
        );
        assert!(
            w[1]["best_objective"].as_f64().unwrap() <= w[0]["best_objective"].as_f64().unwrap(),
            "{seen:?}"
        );
    }
    let last = seen.last().unwrap();
    let mut vars: Vec<&str> = last["best_design"]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    vars.sort_unstable();
    assert_eq!(vars, vec!["f_t", "k", "k_h"], "{last}");
    let r = s.get_json(&format!("/v1/studies/{id}/result")).await;
    let best = r["best"]["objective"].as_f64().unwrap();
    assert!(
        best <= last["best_objective"].as_f64().unwrap(),
        "{best} vs {last}"
    );
    // What was shown is an evaluation of the history, with its design.
    let n = last["evaluations"].as_u64().unwrap() as usize;
    let history = r["history"].as_array().unwrap();
    assert!(
        history
            .iter()
            .take(n)
            .any(|h| h["objective"] == last["best_objective"]
                && vars.iter().all(|v| h[*v] == last["best_design"][*v])),
        "{last} is not among the first {n} evaluations"
    );
}
