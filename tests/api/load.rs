//! Load figures for BENCHMARKS.md (ignored by default; run with
//! `cargo test --release --test api load -- --ignored --nocapture`).

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::helpers::{long_spec, padded_spec, quick_spec, Options, TestServer};

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn rss_kb(pid: u32, key: &str) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find(|l| l.starts_with(key))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
#[ignore = "load figures; run explicitly"]
async fn load_figures() {
    let s = Arc::new(
        TestServer::spawn_with(Options {
            extra: vec!["--queue-limit".into(), "100000".into()],
            ..Default::default()
        })
        .await,
    );
    // Keep every worker busy for the whole measurement.
    let mut busy = Vec::new();
    for _ in 0..4 {
        busy.push(s.submit_ok(&long_spec()).await);
    }
    s.wait_for(&busy[0], Duration::from_secs(20), |st| {
        st["status"] == "running"
    })
    .await;

    // Submissions per second: 16 clients, 125 POSTs each.
    let (clients, per_client) = (16, 125);
    let t0 = Instant::now();
    let mut tasks = Vec::new();
    for _ in 0..clients {
        let s = s.clone();
        tasks.push(tokio::spawn(async move {
            let mut ids = Vec::new();
            for _ in 0..per_client {
                ids.push(s.submit_ok(&quick_spec()).await);
            }
            ids
        }));
    }
    let mut ids = Vec::new();
    for t in tasks {
        ids.extend(t.await.unwrap());
    }
    let submit_s = t0.elapsed().as_secs_f64();
    let n = ids.len();

    // Status latency while all workers are busy: 8 clients, 500 GETs each.
    let target = busy[1].clone();
    let mut tasks = Vec::new();
    let t1 = Instant::now();
    for _ in 0..8 {
        let s = s.clone();
        let target = target.clone();
        tasks.push(tokio::spawn(async move {
            let mut lat = Vec::new();
            for _ in 0..500 {
                let t = Instant::now();
                let r = s.get(&format!("/v1/studies/{target}")).await;
                assert_eq!(r.status(), 200);
                let _ = r.bytes().await;
                lat.push(t.elapsed());
            }
            lat
        }));
    }
    let mut lat = Vec::new();
    for t in tasks {
        lat.extend(t.await.unwrap());
    }
    let get_s = t1.elapsed().as_secs_f64();
    lat.sort();
    let running = s.study(&target).await;
    let pid = s.pid();
    println!(
        "submissions: {n} in {submit_s:.2} s = {:.0}/s",
        n as f64 / submit_s
    );
    println!(
        "GET /v1/studies/{{id}} while busy (status {}): {} requests in {get_s:.2} s = {:.0}/s; p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        running["status"],
        lat.len(),
        lat.len() as f64 / get_s,
        percentile(&lat, 0.5).as_secs_f64() * 1e3,
        percentile(&lat, 0.99).as_secs_f64() * 1e3,
        lat.last().unwrap().as_secs_f64() * 1e3,
    );
    println!(
        "server memory: VmRSS {} kB, VmHWM {} kB",
        rss_kb(pid, "VmRSS:"),
        rss_kb(pid, "VmHWM:")
    );
    for id in &busy {
        s.req(reqwest::Method::POST, &format!("/v1/studies/{id}/cancel"))
            .send()
            .await
            .unwrap();
    }
}

/// Peak VmRSS [kB] of `pid` while `work` runs (sampled every 10 ms).
async fn peak_rss_during<F: std::future::Future>(pid: u32, work: F) -> (u64, F::Output) {
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sampler = {
        let stop = stop.clone();
        tokio::spawn(async move {
            let mut peak = 0;
            while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                peak = peak.max(rss_kb(pid, "VmRSS:"));
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
            peak.max(rss_kb(pid, "VmRSS:"))
        })
    };
    let out = work.await;
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    (sampler.await.unwrap(), out)
}

fn median_of(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Memory under heavy reads (BENCHMARKS.md, target: RSS < 300 MB): 10 parallel plot
/// reads of a 44 MB result (a 600-s simulate at output_step_s 0.003), and 16 parallel
/// 500-row lists over 200 stored 1 MB specs. The data is made first; the server is then
/// restarted on it, so the figures are those of a server serving stored results.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
#[ignore = "load figures; run explicitly"]
async fn memory_under_heavy_reads() {
    let extra: Vec<String> = ["--body-limit-bytes", "2000000", "--queue-limit", "100000"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut s = TestServer::spawn_with(Options {
        extra: extra.clone(),
        ..Default::default()
    })
    .await;
    let big = s
        .submit_ok(
            &serde_json::json!({"kind":"simulate","speed_mph":15,"duration_s":600,
            "solver":{"output_step_s":0.003}}),
        )
        .await;
    s.wait_terminal(&big, Duration::from_secs(120)).await;
    let result_bytes = s
        .get(&format!("/v1/studies/{big}/result"))
        .await
        .bytes()
        .await
        .unwrap()
        .len();
    let spec = padded_spec(1_000_000);
    let spec_bytes = spec.to_string().len();
    for _ in 0..200 {
        s.submit_ok(&spec).await;
    }
    // Let them all run (milliseconds each) before the restart.
    for _ in 0..600 {
        let l = s.get_json("/v1/studies?status=queued&limit=1").await;
        if l["items"].as_array().unwrap().is_empty() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let dir = s.dir.clone();
    s.terminate();
    drop(s);
    println!(
        "data: result {:.1} MB, 200 specs of {:.2} MB",
        result_bytes as f64 / 1e6,
        spec_bytes as f64 / 1e6
    );

    let (mut plot_peaks, mut plot_times, mut list_peaks, mut list_times) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for run in 0..3 {
        let s = Arc::new(
            TestServer::spawn_with(Options {
                extra: extra.clone(),
                dir: Some(dir.clone()),
                ..Default::default()
            })
            .await,
        );
        let pid = s.pid();
        let idle = rss_kb(pid, "VmRSS:");
        let plots = async {
            let t0 = Instant::now();
            let mut tasks = Vec::new();
            for _ in 0..10 {
                let s = s.clone();
                let path = format!("/v1/studies/{big}/plots/rock_angle.svg");
                tasks.push(tokio::spawn(async move {
                    let r = s.get(&path).await;
                    assert_eq!(r.status(), 200);
                    r.bytes().await.unwrap().len()
                }));
            }
            let mut svg = 0;
            for t in tasks {
                svg = t.await.unwrap();
            }
            (t0.elapsed(), svg)
        };
        let (plot_peak, (plot_t, svg)) = peak_rss_during(pid, plots).await;
        let lists = async {
            let t0 = Instant::now();
            let mut tasks = Vec::new();
            for _ in 0..16 {
                let s = s.clone();
                tasks.push(tokio::spawn(async move {
                    let v = s.get_json("/v1/studies?limit=500").await;
                    v["items"].as_array().unwrap().len()
                }));
            }
            let mut rows = 0;
            for t in tasks {
                rows = t.await.unwrap();
            }
            (t0.elapsed(), rows)
        };
        let (list_peak, (list_t, rows)) = peak_rss_during(pid, lists).await;
        println!(
            "run {run}: idle {:.0} MB; 10 plot reads: peak {:.0} MB in {:.2} s (svg {:.1} MB); \
             16 lists of {rows} rows: peak {:.0} MB in {:.2} s; VmHWM {:.0} MB",
            idle as f64 / 1024.0,
            plot_peak as f64 / 1024.0,
            plot_t.as_secs_f64(),
            svg as f64 / 1e6,
            list_peak as f64 / 1024.0,
            list_t.as_secs_f64(),
            rss_kb(pid, "VmHWM:") as f64 / 1024.0
        );
        plot_peaks.push(plot_peak as f64 / 1024.0);
        plot_times.push(plot_t.as_secs_f64());
        list_peaks.push(list_peak as f64 / 1024.0);
        list_times.push(list_t.as_secs_f64());
    }
    let (pp, lp) = (median_of(plot_peaks), median_of(list_peaks));
    println!(
        "median of 3: plots peak {pp:.0} MB in {:.2} s; lists peak {lp:.0} MB in {:.2} s",
        median_of(plot_times),
        median_of(list_times)
    );
    assert!(pp < 300.0 && lp < 300.0, "over the 300 MB target");
}
