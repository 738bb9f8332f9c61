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
