//! The `rockstudy` command as a user runs it.

use std::io::Write;
use std::process::{Command, Stdio};

fn rockstudy(args: &[&str], stdin: &str) -> (i32, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rockstudy"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn run_prints_the_result_json_with_the_required_fields() {
    let (code, out, _) = rockstudy(
        &["run", "-"],
        r#"{"kind":"simulate","model":"mcm","speed_mph":15,"duration_s":3}"#,
    );
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    for k in [
        "max_abs_rock_angle_deg",
        "max_abs_rock_angle_rad",
        "wheel_lift",
        "time_series",
    ] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
    let ts = v["time_series"].as_object().unwrap();
    assert_eq!(ts.keys().next().unwrap(), "t_s");
    let n = ts["t_s"].as_array().unwrap().len();
    assert!(ts.values().all(|c| c.as_array().unwrap().len() == n));
}

#[test]
fn an_invalid_spec_exits_2_naming_the_field() {
    let (code, _, err) = rockstudy(
        &["run", "-"],
        r#"{"kind":"simulate","speed_mph":15,"vehicle":{"m_c":-1}}"#,
    );
    assert_eq!(code, 2);
    assert!(err.contains("vehicle.m_c"), "{err}");
    let (code, _, err) = rockstudy(
        &["run", "-"],
        r#"{"kind":"sweep","speeds_mph":{"from":20,"to":10,"step":1}}"#,
    );
    assert_eq!(code, 2);
    assert!(err.contains("speeds_mph.to"), "{err}");
    // The curve objective's own step range (0.01–5 mph), from a spec file; the same spec
    // with a 1 mph step is valid.
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join("spec.json");
    std::fs::write(
        &spec,
        r#"{"kind":"optimize","model":"scm","objective":"worst_stable_amplitude","speeds_mph":{"from":10,"to":12,"step":6},"duration_s":1,"design":{"k":[30000,50000]}}"#,
    )
    .unwrap();
    let (code, _, err) = rockstudy(&["run", spec.to_str().unwrap()], "");
    assert_eq!(code, 2);
    assert!(
        err.contains(
            "speeds_mph.step: for objective worst_stable_amplitude: must be between 0.01 and 5"
        ),
        "{err}"
    );
    let (code, _, err) = rockstudy(&["run", "-"], "{not json");
    assert_eq!(code, 2);
    assert!(err.contains("invalid JSON"), "{err}");
    let (code, _, _) = rockstudy(&["run", "/nonexistent/spec.json"], "");
    assert_eq!(code, 2);
}

#[test]
fn csv_of_a_kind_without_a_table_exits_2_before_computing() {
    // Issue 16 bug 7: this computed for 14 s, then exited 1.
    let (code, out, _) = rockstudy(&["examples", "monte-carlo-17mph"], "");
    assert_eq!(code, 0);
    let t = std::time::Instant::now();
    let (code, stdout, err) = rockstudy(&["run", "-", "--csv"], &out);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("no table"), "{err}");
    assert!(stdout.is_empty());
    // Nothing was computed: the study alone takes seconds.
    assert!(
        t.elapsed() < std::time::Duration::from_secs(2),
        "{:?}",
        t.elapsed()
    );
}

#[test]
fn a_wrongly_typed_field_does_not_hide_the_other_errors() {
    // Issue 16 bug 6.
    let (code, _, err) = rockstudy(
        &["run", "-"],
        r#"{"kind":"sweep","vehicle":{"m_c":-1,"k":"x"},"speeds_mph":{"from":20,"to":5,"step":1}}"#,
    );
    assert_eq!(code, 2);
    for f in ["vehicle.k", "vehicle.m_c", "speeds_mph.to"] {
        assert!(err.contains(f), "{f} missing: {err}");
    }
}

#[test]
fn every_example_runs_from_the_cli_listing() {
    let (code, out, _) = rockstudy(&["examples"], "");
    assert_eq!(code, 0);
    assert!(out.lines().count() >= 9);
    let (code, out, _) = rockstudy(&["examples", "simulate-scm-15mph"], "");
    assert_eq!(code, 0);
    let (code, csv, _) = rockstudy(&["run", "-", "--csv"], &out);
    assert_eq!(code, 0);
    assert!(csv.starts_with("t_s,"));
}

#[test]
fn node_roles_that_cannot_work_on_sqlite_exit_2_saying_why() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("r.db").display().to_string();
    let (code, _, err) = rockstudy(&["worker", "--db", &db], "");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--db") && err.contains("PostgreSQL"), "{err}");
    let (code, _, err) = rockstudy(&["serve", "--db", &db, "--workers", "0"], "");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--workers 0"), "{err}");
    let (code, _, err) = rockstudy(
        &[
            "worker",
            "--db",
            "postgres://127.0.0.1:1/x",
            "--lease-s",
            "0.2",
        ],
        "",
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--lease-s must be between 1 and 3600"),
        "{err}"
    );
    let (code, _, err) = rockstudy(
        &[
            "worker",
            "--db",
            "postgres://127.0.0.1:1/x",
            "--chunk-size",
            "0",
        ],
        "",
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--chunk-size must be between 1 and 100000"),
        "{err}"
    );
}

#[test]
fn addr_takes_host_names_and_a_bad_one_exits_2_saying_host_port() {
    let (code, out, _) = rockstudy(&["serve", "--help"], "");
    assert_eq!(code, 0);
    assert!(out.contains("--addr <HOST:PORT>"), "{out}");
    for flag in [
        "--header-timeout-s",
        "--keep-alive-s",
        "--body-timeout-s",
        "--max-connections",
        "--max-streams-per-client",
        "--heavy-reads",
        "--retain-days",
        "--retain-bytes",
        "--quick-slots",
    ] {
        assert!(out.contains(flag), "{flag} missing from the help");
    }
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("r.db").display().to_string();
    for bad in ["localhost", "no-such-host.invalid:80", "1.2.3.4"] {
        let (code, _, err) = rockstudy(&["serve", "--db", &db, "--addr", bad], "");
        assert_eq!(code, 2, "{bad}: {err}");
        assert!(err.contains("--addr") && err.contains("HOST:PORT"), "{err}");
    }
    let (code, _, err) = rockstudy(&["serve", "--db", &db, "--retain-days=-1"], "");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--retain-days"), "{err}");
    let (code, _, err) = rockstudy(&["healthcheck", "--addr", "localhost"], "");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("HOST:PORT"), "{err}");
}
