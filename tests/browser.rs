//! Real-browser test of the dashboard: starts the real server, drives headless Chromium
//! (submits an example sweep from the page, waits for it to finish, sees its plot), fails
//! on any JavaScript error, and captures screenshots into `target/artifacts/`.
//!
//! The tests are `#[ignore]`d, so a plain `cargo test` never counts them as passed on a
//! machine without a browser; `.ci/run` installs Debian's chromium and runs them
//! (`cargo test --release --test browser -- --ignored`). Run that way, a test fails when
//! no `chromium` is on PATH (or at `ROCKSTUDY_CHROMIUM`).

#[allow(dead_code)]
#[path = "api/helpers.rs"]
mod helpers;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use helpers::TestServer;

fn chromium() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("ROCKSTUDY_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    for dir in std::env::split_paths(&path) {
        for name in ["chromium", "chromium-browser", "google-chrome"] {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

fn require_chromium() -> PathBuf {
    chromium().unwrap_or_else(|| {
        panic!(
            "this test needs chromium on PATH (or ROCKSTUDY_CHROMIUM); .ci/run installs Debian's chromium"
        )
    })
}

fn artifacts() -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/artifacts");
    std::fs::create_dir_all(&d).expect("artifacts dir");
    d
}

/// Run headless Chromium with `args` on `url`; (stdout, stderr), killed after 45 s.
fn run_chromium(bin: &Path, profile: &Path, args: &[&str], url: &str) -> (String, String) {
    let dir = tempfile::tempdir().expect("tempdir");
    let out_path = dir.path().join("stdout");
    let err_path = dir.path().join("stderr");
    let mut child = Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-extensions",
            "--no-first-run",
            "--no-default-browser-check",
            "--enable-logging=stderr",
            "--v=0",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(url)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).unwrap())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .spawn()
        .expect("start chromium");
    let deadline = Instant::now() + Duration::from_secs(45);
    loop {
        if child.try_wait().expect("wait chromium").is_some() {
            break;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "chromium did not finish in 45 s; stderr:\n{}",
                std::fs::read_to_string(&err_path).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    (
        std::fs::read_to_string(&out_path).unwrap_or_default(),
        std::fs::read_to_string(&err_path).unwrap_or_default(),
    )
}

/// The text of `<div id="errors" ...>...</div>` (JS errors the page recorded).
fn recorded_errors(dom: &str) -> String {
    let Some(i) = dom.find("id=\"errors\"") else {
        return "(no #errors element: the page did not load)".into();
    };
    let rest = &dom[i..];
    let start = rest.find('>').map_or(0, |j| j + 1);
    let end = rest
        .find("</div>\n<main")
        .or_else(|| rest.find("<main"))
        .unwrap_or(rest.len());
    rest[start..end.max(start)].to_string()
}

fn assert_no_js_errors(dom: &str, stderr: &str, what: &str) {
    let errs = recorded_errors(dom);
    assert!(
        !errs.contains("js-error") && !dom.contains("data-js-errors"),
        "{what}: the page recorded JavaScript errors: {errs}"
    );
    let uncaught: Vec<&str> = stderr
        .lines()
        .filter(|l| {
            l.contains("CONSOLE")
                && (l.contains("Uncaught")
                    || l.contains("TypeError")
                    || l.contains("ReferenceError"))
        })
        .collect();
    assert!(uncaught.is_empty(), "{what}: console errors: {uncaught:#?}");
}

fn body_state(dom: &str) -> Option<String> {
    let i = dom.find("<body")?;
    let tag = &dom[i..i + dom[i..].find('>')?];
    let j = tag.find("data-state=\"")? + "data-state=\"".len();
    Some(tag[j..j + tag[j..].find('"')?].to_string())
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn the_dashboard_submits_an_example_sweep_and_shows_its_plot() {
    let bin = require_chromium();
    let t0 = Instant::now();
    let s = TestServer::spawn().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let base = s.base.clone();

    // 1. The page submits an (edited, smaller) example sweep, follows it to the end and
    //    shows its plot.
    let edit = r#"{"speeds_mph":{"from":8,"to":25,"step":1},"duration_s":5}"#;
    let url = format!("{base}/?submit=fig-4.10-mcm-transient-sweep&edit={edit}");
    let (b2, p2, u2) = (bin.clone(), profile.path().to_path_buf(), url.clone());
    let (dom, stderr) = tokio::task::spawn_blocking(move || {
        run_chromium(
            &b2,
            &p2,
            &["--virtual-time-budget=120000", "--dump-dom"],
            &u2,
        )
    })
    .await
    .unwrap();
    std::fs::write(artifacts().join("dashboard-submit.html"), &dom).unwrap();
    assert_no_js_errors(&dom, &stderr, "submit");
    let items = s.get_json("/v1/studies").await["items"]
        .as_array()
        .unwrap()
        .clone();
    assert_eq!(
        items.len(),
        1,
        "the page submitted exactly one study; DOM saved to target/artifacts/dashboard-submit.html; stderr tail:\n{}",
        stderr.lines().rev().take(20).collect::<Vec<_>>().join("\n")
    );
    let id = items[0]["id"].as_str().unwrap().to_string();
    assert_eq!(items[0]["kind"], "sweep");
    let mut dom = dom;
    if body_state(&dom).as_deref() != Some("succeeded") {
        // Headless virtual time can run out before a slow machine finishes the study: the
        // page must at least be following it; then reopen it once it is done.
        let state = body_state(&dom);
        assert!(
            matches!(state.as_deref(), Some("submitting" | "queued" | "running")),
            "the page is not following the study: data-state {state:?}"
        );
        eprintln!("the study outran the virtual time budget (page at {state:?}); reopening it");
        s.wait_terminal(&id, Duration::from_secs(30)).await;
        let (b, p, u) = (
            bin.clone(),
            profile.path().to_path_buf(),
            format!("{base}/?study={id}"),
        );
        let (d, e) = tokio::task::spawn_blocking(move || {
            run_chromium(&b, &p, &["--virtual-time-budget=10000", "--dump-dom"], &u)
        })
        .await
        .unwrap();
        assert_no_js_errors(&d, &e, "reopen");
        dom = d;
    }
    assert_eq!(body_state(&dom).as_deref(), Some("succeeded"));
    assert_eq!(s.study(&id).await["status"], "succeeded");
    let img = format!("src=\"/v1/studies/{id}/plots/sweep.svg\"");
    assert!(dom.contains(&img), "no <img {img}> in the DOM");
    assert!(dom.contains("data-plot=\"sweep\""));
    assert!(dom.contains("peak max |θc| [deg]"), "key numbers missing");
    assert!(
        dom.contains(&format!("/v1/studies/{id}/result?format=csv")),
        "CSV link missing"
    );

    // 2. Screenshot of the study view.
    let shot = artifacts().join("dashboard-study.png");
    let _ = std::fs::remove_file(&shot);
    let (b3, p3) = (bin.clone(), profile.path().to_path_buf());
    let shot_arg = format!("--screenshot={}", shot.display());
    let u3 = format!("{base}/?study={id}");
    tokio::task::spawn_blocking(move || {
        run_chromium(
            &b3,
            &p3,
            &[
                "--virtual-time-budget=10000",
                "--window-size=1280,900",
                "--hide-scrollbars",
                &shot_arg,
            ],
            &u3,
        )
    })
    .await
    .unwrap();
    let png = std::fs::read(&shot).expect("screenshot written");
    assert!(png.starts_with(b"\x89PNG"), "screenshot is a PNG");
    assert!(
        png.len() > 10_000,
        "screenshot is not blank ({} bytes)",
        png.len()
    );
    eprintln!(
        "browser test took {:?}; screenshot {}",
        t0.elapsed(),
        shot.display()
    );
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn the_form_shows_validation_errors_inline() {
    let bin = require_chromium();
    let s = TestServer::spawn().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let url = format!(
        "{}/?submit=fig-4.10-mcm-transient-sweep&edit={}",
        s.base, r#"{"duration_s":-1}"#
    );
    let p = profile.path().to_path_buf();
    let (dom, stderr) = tokio::task::spawn_blocking(move || {
        run_chromium(
            &bin,
            &p,
            &["--virtual-time-budget=10000", "--dump-dom"],
            &url,
        )
    })
    .await
    .unwrap();
    std::fs::write(artifacts().join("dashboard-invalid.html"), &dom).unwrap();
    assert_no_js_errors(&dom, &stderr, "invalid submit");
    assert_eq!(body_state(&dom).as_deref(), Some("invalid"));
    assert!(
        dom.contains("data-field=\"duration_s\""),
        "no inline error for duration_s"
    );
    let items = s.get_json("/v1/studies").await["items"]
        .as_array()
        .unwrap()
        .clone();
    assert!(items.is_empty(), "an invalid spec created a study");
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn the_list_follows_a_running_study_over_its_event_stream() {
    let bin = require_chromium();
    let s = TestServer::spawn_with(helpers::Options {
        workers: Some(1),
        ..Default::default()
    })
    .await;
    let id = s.submit_ok(&helpers::long_spec()).await;
    s.wait_for(&id, Duration::from_secs(20), |v| v["status"] == "running")
        .await;
    let profile = tempfile::tempdir().expect("profile dir");
    let (p, u) = (profile.path().to_path_buf(), format!("{}/", s.base));
    let (dom, stderr) = tokio::task::spawn_blocking(move || {
        run_chromium(&bin, &p, &["--virtual-time-budget=3000", "--dump-dom"], &u)
    })
    .await
    .unwrap();
    std::fs::write(artifacts().join("dashboard-list.html"), &dom).unwrap();
    assert_no_js_errors(&dom, &stderr, "list");
    let row = dom
        .find(&format!("data-id=\"{id}\""))
        .map(|i| &dom[i..i + dom[i..].find('>').unwrap_or(0)])
        .unwrap_or_else(|| panic!("no row for {id} in the list"));
    assert!(
        row.contains("data-live-events=\""),
        "the row of a running study received no SSE event: {row}"
    );
    let r = s
        .req(reqwest::Method::POST, &format!("/v1/studies/{id}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn a_study_not_shown_to_be_converged_shows_a_warning() {
    let bin = require_chromium();
    let s = TestServer::spawn().await;
    let profile = tempfile::tempdir().expect("profile dir");
    // The old default (regularized friction, RK4 at 1 ms) is not converged; the new one is.
    let bad = s
        .submit_ok(
            &serde_json::json!({"kind": "simulate", "model": "scm", "speed_mph": 10,
            "duration_s": 6, "solver": {"friction": "regularized"}}),
        )
        .await;
    let good = s
        .submit_ok(
            &serde_json::json!({"kind": "simulate", "model": "scm", "speed_mph": 10,
            "duration_s": 6}),
        )
        .await;
    for id in [&bad, &good] {
        s.wait_terminal(id, Duration::from_secs(30)).await;
    }
    for (id, warned) in [(&bad, true), (&good, false)] {
        let (b, p, u) = (
            bin.clone(),
            profile.path().to_path_buf(),
            format!("{}/?study={id}", s.base),
        );
        let (dom, err) = tokio::task::spawn_blocking(move || {
            run_chromium(&b, &p, &["--virtual-time-budget=10000", "--dump-dom"], &u)
        })
        .await
        .unwrap();
        assert_no_js_errors(&dom, &err, "numerics warning");
        assert_eq!(body_state(&dom).as_deref(), Some("succeeded"));
        let i = dom
            .find("id=\"numerics-warning\"")
            .expect("warning element");
        let tag = &dom[dom[..i].rfind('<').unwrap()..i + dom[i..].find('>').unwrap()];
        assert_eq!(!tag.contains("hidden"), warned, "{tag}");
        assert_eq!(dom.contains("Not shown to be converged"), warned);
        if !warned {
            assert!(
                dom.contains("converged, error estimate"),
                "numerics key number missing"
            );
        }
    }
}

// ------------------------------------------------------------ issue 16

/// The value of attribute `attr` of the element with id `id` in a dumped DOM.
fn attr_of(dom: &str, id: &str, attr: &str) -> Option<String> {
    let i = dom.find(&format!("id=\"{id}\""))?;
    let start = dom[..i].rfind('<')?;
    let tag = &dom[start..i + dom[i..].find('>')?];
    let key = format!(" {attr}=\"");
    let j = tag.find(&key)? + key.len();
    Some(tag[j..j + tag[j..].find('"')?].to_string())
}

/// The body's `data-*` attribute `name`.
fn body_attr(dom: &str, name: &str) -> Option<String> {
    let i = dom.find("<body")?;
    let tag = &dom[i..i + dom[i..].find('>')?];
    let key = format!("{name}=\"");
    let j = tag.find(&key)? + key.len();
    Some(tag[j..j + tag[j..].find('"')?].to_string())
}

/// The text inside the element with id `id` (up to its first closing tag).
fn text_of(dom: &str, id: &str) -> String {
    let Some(i) = dom.find(&format!("id=\"{id}\"")) else {
        return String::new();
    };
    let rest = &dom[i..];
    let start = rest.find('>').map_or(0, |j| j + 1);
    let end = rest[start..].find("</").map_or(rest.len(), |j| start + j);
    rest[start..end].to_string()
}

/// Dump the DOM of `url` after `budget_ms` of virtual time; fails on JS errors.
async fn dump(bin: &Path, profile: &Path, url: &str, budget_ms: u64, what: &str) -> String {
    let (b, p, u) = (bin.to_path_buf(), profile.to_path_buf(), url.to_string());
    let budget = format!("--virtual-time-budget={budget_ms}");
    let (dom, stderr) =
        tokio::task::spawn_blocking(move || run_chromium(&b, &p, &[&budget, "--dump-dom"], &u))
            .await
            .unwrap();
    std::fs::write(artifacts().join(format!("dashboard-{what}.html")), &dom).unwrap();
    assert_no_js_errors(&dom, &stderr, what);
    dom
}

async fn study_count(s: &TestServer) -> usize {
    s.get_json("/v1/studies").await["items"]
        .as_array()
        .unwrap()
        .len()
}

/// Bug 1: with one event stream per active row, 15 running or queued studies took the
/// browser's 6 connections to the host and a finished study took a minute to open.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn fifteen_active_studies_do_not_block_opening_a_finished_one() {
    let bin = require_chromium();
    let s = TestServer::spawn_with(helpers::Options {
        workers: Some(1),
        ..Default::default()
    })
    .await;
    let done = s
        .submit_ok(
            &serde_json::json!({"kind":"simulate","model":"mcm","speed_mph":15,
            "duration_s":2,"name":"finished one"}),
        )
        .await;
    s.wait_terminal(&done, Duration::from_secs(30)).await;
    let mut active = Vec::new();
    for i in 0..15 {
        let mut spec = helpers::long_spec();
        spec["duration_s"] = serde_json::json!(30 + i);
        active.push(s.submit_ok(&spec).await);
    }
    s.wait_for(&active[0], Duration::from_secs(20), |v| {
        v["status"] == "running"
    })
    .await;
    let profile = tempfile::tempdir().expect("profile dir");
    let url = format!("{}/?study={done}", s.base);
    let dom = dump(&bin, profile.path(), &url, 5000, "busy-list").await;
    for id in &active {
        let r = s
            .req(reqwest::Method::POST, &format!("/v1/studies/{id}/cancel"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 202);
    }
    assert_eq!(
        body_state(&dom).as_deref(),
        Some("succeeded"),
        "the finished study did not open beside 15 active ones"
    );
    assert_eq!(
        attr_of(&dom, "study-view", "data-study").as_deref(),
        Some(done.as_str())
    );
    let ms: u64 = attr_of(&dom, "study-view", "data-open-ms")
        .and_then(|v| v.parse().ok())
        .expect("data-open-ms");
    assert!(ms < 2000, "the study took {ms} ms to open");
    assert_eq!(body_attr(&dom, "data-list-rows").as_deref(), Some("16"));
}

/// Bug 2: `/?submit=<example>` is replaced by the study's own URL once submitted, so a
/// reload (the browser loading the page's URL again) shows the study and submits nothing.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn reloading_a_submit_link_does_not_submit_again() {
    let bin = require_chromium();
    let s = TestServer::spawn().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let url = format!(
        "{}/?submit=simulate-mcm-15mph&edit={}",
        s.base, r#"{"duration_s":2}"#
    );
    let dom = dump(&bin, profile.path(), &url, 10000, "submit-once").await;
    assert_eq!(study_count(&s).await, 1);
    let id = s.get_json("/v1/studies").await["items"][0]["id"]
        .as_str()
        .unwrap()
        .to_string();
    let now = body_attr(&dom, "data-url").expect("the page tells its URL (data-url)");
    assert!(!now.contains("submit="), "the URL still submits: {now}");
    assert!(now.ends_with(&format!("#/studies/{id}")), "{now}");
    s.wait_terminal(&id, Duration::from_secs(30)).await;
    let dom = dump(&bin, profile.path(), &now, 10000, "reload").await;
    assert_eq!(study_count(&s).await, 1, "the reload submitted again");
    assert_eq!(body_state(&dom).as_deref(), Some("succeeded"));
    assert_eq!(
        attr_of(&dom, "study-view", "data-study").as_deref(),
        Some(id.as_str())
    );
}

/// Bug 8: after a 422, a malformed JSON text shows its own error and nothing of the 422.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn a_malformed_spec_after_a_rejected_one_shows_only_the_new_error() {
    let bin = require_chromium();
    let s = TestServer::spawn().await;
    let profile = tempfile::tempdir().expect("profile dir");
    let url = format!(
        "{}/?submit=simulate-mcm-15mph&edit={}&then={}",
        s.base, r#"{"duration_s":-1}"#, "%7Bnot%20json"
    );
    let dom = dump(&bin, profile.path(), &url, 10000, "malformed-after-422").await;
    assert_eq!(body_state(&dom).as_deref(), Some("invalid-again"));
    let status = text_of(&dom, "submit-status");
    assert!(
        !status.contains("422") && !status.contains("rejected"),
        "stale status: {status}"
    );
    let errors = &dom[dom.find("id=\"form-errors\"").unwrap()..];
    let errors = &errors[..errors.find("</ul>").unwrap()];
    assert!(errors.contains("not valid JSON"), "{errors}");
    assert!(
        !errors.contains("duration_s"),
        "the 422's error is still shown: {errors}"
    );
    assert_eq!(study_count(&s).await, 0);
}

/// Deep links (`/#/studies/{short id}`) open the study; its labels, actions and only the
/// downloads it has (a Monte Carlo result has no table: no CSV link) are shown.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn a_deep_link_opens_the_study_with_its_labels_actions_and_downloads() {
    let bin = require_chromium();
    let s = TestServer::spawn().await;
    let id = s
        .submit_ok(
            &serde_json::json!({"kind":"monte_carlo","speed_mph":17,"realizations":2,
            "seed":1,"name":"MC check","tags":["review"],"notes":"two realizations"}),
        )
        .await;
    s.submit_ok(&helpers::quick_spec()).await;
    assert_eq!(
        s.wait_terminal(&id, Duration::from_secs(60)).await["status"],
        "succeeded"
    );
    let profile = tempfile::tempdir().expect("profile dir");
    let url = format!("{}/#/studies/{}", s.base, &id[..8]);
    let dom = dump(&bin, profile.path(), &url, 10000, "deep-link").await;
    assert_eq!(body_state(&dom).as_deref(), Some("succeeded"));
    assert_eq!(
        attr_of(&dom, "study-view", "data-study").as_deref(),
        Some(id.as_str())
    );
    assert!(
        body_attr(&dom, "data-url").is_some_and(|u| u.ends_with(&format!("#/studies/{id}"))),
        "the short id is replaced by the full one in the URL"
    );
    assert!(text_of(&dom, "study-title").contains("MC check"));
    assert!(
        dom.contains("two realizations") && dom.contains(">review<"),
        "labels"
    );
    assert!(
        !dom.contains("format=csv"),
        "a CSV link for a result without a table"
    );
    assert!(dom.contains(&format!("download=\"MC_check-{}.json\"", &id[..8])));
    assert!(dom.contains(&format!("href=\"/v1/studies/{id}/report\"")));
    for action in ["act-delete", "act-spec", "act-resubmit", "act-labels"] {
        assert!(dom.contains(&format!("id=\"{action}\"")), "{action}");
    }
    assert!(dom.contains("data-plot=\"psd_comparison\""));
}

/// The compare view of two sweeps: key numbers, verdicts, the parameter that differs and
/// the overlay plot.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn the_compare_view_shows_two_sweeps_side_by_side() {
    let bin = require_chromium();
    let s = TestServer::spawn().await;
    let sweep = |c_t: f64, name: &str| {
        serde_json::json!({"kind":"sweep","model":"scm","speeds_mph":{"from":10,"to":14,"step":1},
            "duration_s":3,"vehicle":{"c_t":c_t},"name":name})
    };
    let a = s.submit_ok(&sweep(200.0, "Baseline")).await;
    let b = s.submit_ok(&sweep(800.0, "Candidate")).await;
    for id in [&a, &b] {
        s.wait_terminal(id, Duration::from_secs(60)).await;
    }
    let profile = tempfile::tempdir().expect("profile dir");
    let url = format!("{}/#/compare?ids={},{}", s.base, &a[..8], &b[..8]);
    let dom = dump(&bin, profile.path(), &url, 10000, "compare").await;
    assert_eq!(body_state(&dom).as_deref(), Some("compared"));
    let diffs = &dom[dom.find("id=\"differences\"").expect("differences table")..];
    let diffs = &diffs[..diffs.find("</table>").unwrap()];
    assert!(diffs.contains("vehicle.c_t"), "{diffs}");
    assert!(
        diffs.contains(">200<") && diffs.contains(">800<"),
        "{diffs}"
    );
    assert!(dom.contains("Baseline ") && dom.contains("Candidate "));
    assert!(dom.contains("peak max |θc| [deg]"));
    assert!(dom.contains("data-verdict=\"criteria\"") && dom.contains("data-verdict=\"numerics\""));
    assert!(
        dom.contains("src=\"/v1/compare/plots/sweep.svg?ids="),
        "overlay plot"
    );
    assert!(dom.contains("/v1/compare/report?ids="), "report link");
    let shot = artifacts().join("dashboard-compare.png");
    let shot_arg = format!("--screenshot={}", shot.display());
    let (b2, p2) = (bin.clone(), profile.path().to_path_buf());
    tokio::task::spawn_blocking(move || {
        run_chromium(
            &b2,
            &p2,
            &[
                "--virtual-time-budget=10000",
                "--window-size=1280,1400",
                "--hide-scrollbars",
                &shot_arg,
            ],
            &url,
        )
    })
    .await
    .unwrap();
    assert!(std::fs::read(&shot).is_ok_and(|p| p.starts_with(b"\x89PNG")));
}

/// Named and tagged studies in the list, filtered by a link (`/#/?tag=…&name=…`).
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn the_list_shows_names_and_tags_and_filters_by_them() {
    let bin = require_chromium();
    let s = TestServer::spawn().await;
    let labelled = |name: &str, tags: serde_json::Value| {
        let mut spec = helpers::quick_spec();
        spec["name"] = serde_json::json!(name);
        spec["tags"] = tags;
        spec
    };
    let a = s
        .submit_ok(&labelled("Baseline car", serde_json::json!(["review"])))
        .await;
    let b = s
        .submit_ok(&labelled(
            "Group-1 optimum",
            serde_json::json!(["review", "group1"]),
        ))
        .await;
    let c = s.submit_ok(&helpers::quick_spec()).await;
    let profile = tempfile::tempdir().expect("profile dir");
    let dom = dump(
        &bin,
        profile.path(),
        &format!("{}/", s.base),
        5000,
        "list-names",
    )
    .await;
    assert_eq!(body_attr(&dom, "data-list-rows").as_deref(), Some("3"));
    assert!(
        dom.contains(">Baseline car<") && dom.contains(">group1<"),
        "names and tags shown"
    );
    let url = format!("{}/#/?tag=review&name=opt", s.base);
    let dom = dump(&bin, profile.path(), &url, 5000, "list-filtered").await;
    assert_eq!(body_attr(&dom, "data-list-rows").as_deref(), Some("1"));
    assert!(dom.contains(&format!("data-id=\"{b}\"")));
    for other in [&a, &c] {
        assert!(
            !dom.contains(&format!("data-id=\"{other}\"")),
            "{other} is filtered out"
        );
    }
    let dom = dump(
        &bin,
        profile.path(),
        &format!("{}/#/?tag=review", s.base),
        5000,
        "list-tag",
    )
    .await;
    assert_eq!(body_attr(&dom, "data-list-rows").as_deref(), Some("2"));
}

/// Criteria lines and both branches, as a browser renders them: the report of a
/// steady-state sweep (plots inline, so their text is in the rendered DOM) draws the up
/// and down branches, the roll criterion on the roll plot and the wheel-load criterion on
/// the wheel-load plot, and the crosses where points fail.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn a_steady_sweep_report_draws_both_branches_and_the_criteria() {
    let bin = require_chromium();
    let s = TestServer::spawn().await;
    let id = s
        .submit_ok(
            &serde_json::json!({"kind":"sweep","model":"scm","mode":"steady_state",
            "speeds_mph":{"from":10,"to":16,"step":3},"name":"Steady baseline"}),
        )
        .await;
    assert_eq!(
        s.wait_terminal(&id, Duration::from_secs(120)).await["status"],
        "succeeded"
    );
    let profile = tempfile::tempdir().expect("profile dir");
    let url = format!("{}/v1/studies/{id}/report", s.base);
    let (b, p) = (bin.clone(), profile.path().to_path_buf());
    let (dom, _) = tokio::task::spawn_blocking(move || {
        run_chromium(&b, &p, &["--virtual-time-budget=3000", "--dump-dom"], &url)
    })
    .await
    .unwrap();
    std::fs::write(artifacts().join("report-steady-sweep.html"), &dom).unwrap();
    assert!(dom.contains("Steady baseline"), "the report rendered");
    for text in [
        "max |θc| (up)",
        "max |θc| (down)",
        "θc peak to peak (down)",
        "criterion: 6 ° peak to peak",
        "criterion: 10 % of static",
        "min wheel load (up)",
        "min wheel load (down)",
        "up (increasing speed)",
        "down (decreasing speed)",
    ] {
        assert!(dom.contains(text), "the rendered report has no {text:?}");
    }
    assert!(dom.matches("<svg").count() >= 3, "three inline plots");
    // The download opens offline: nothing in the rendered page points outside it.
    for bad in ["http://", "https://", "src=\"/", "href=\"/", "url("] {
        assert!(
            !dom.contains(bad),
            "the rendered report refers outside itself: {bad}"
        );
    }
}

/// A running optimization shows its best design so far in the study view.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs chromium; run by .ci/run"]
async fn a_running_optimization_shows_its_best_so_far() {
    let bin = require_chromium();
    let s = TestServer::spawn().await;
    let id = s
        .submit_ok(
            &serde_json::json!({"kind":"optimize","model":"mcm","preset":"group1",
            "method":"pattern_search","speeds_mph":{"from":10,"to":20,"step":1},
            "duration_s":8,"max_evaluations":400,"starts":3,"tolerance":1e-6}),
        )
        .await;
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let st = s.get_json(&format!("/v1/studies/{id}")).await;
        if st["status"] == "running" && st["progress"]["best"].is_object() {
            break;
        }
        assert!(
            st["status"] == "queued" || st["status"] == "running",
            "ended before a best was shown: {st}"
        );
        assert!(Instant::now() < deadline, "{st}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let profile = tempfile::tempdir().expect("profile dir");
    let url = format!("{}/#/studies/{id}", s.base);
    let dom = dump(&bin, profile.path(), &url, 1500, "best-so-far").await;
    let i = dom.find("id=\"study-best\"").expect("#study-best");
    let tag = &dom[dom[..i].rfind('<').unwrap()..i + dom[i..].find('>').unwrap()];
    if tag.contains("hidden") {
        // The study ended between the API read and the page's: nothing to show then.
        let st = s.get_json(&format!("/v1/studies/{id}")).await;
        assert_ne!(
            st["status"], "running",
            "running, but the best is hidden: {tag}"
        );
        return;
    }
    let text = text_of(&dom, "study-best");
    assert!(text.starts_with("best so far: max |θc| "), "{text}");
    assert!(text.contains(" rad (") && text.contains("°)"), "{text}");
    assert!(
        text.contains(" evaluations (") && text.contains("k_h = "),
        "{text}"
    );
    s.req(reqwest::Method::POST, &format!("/v1/studies/{id}/cancel"))
        .send()
        .await
        .expect("cancel");
}
