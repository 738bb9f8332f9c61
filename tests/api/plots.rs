//! The SVG plot endpoints: every plot of a tiny study of each kind is a well-formed SVG
//! with the expected series and legend; unknown names are 404, unfinished studies 409.

use std::time::Duration;

use serde_json::{json, Value};

use crate::helpers::{long_spec, TestServer};

/// Parse `svg` as XML (`roxmltree`: well-formed, one root) and check that the root is an
/// `<svg>` element.
pub fn parse_svg(svg: &str) -> Result<roxmltree::Document<'_>, String> {
    let doc = roxmltree::Document::parse(svg).map_err(|e| e.to_string())?;
    let root = doc.root_element().tag_name().name();
    if root != "svg" {
        return Err(format!("the root element is <{root}>, not <svg>"));
    }
    Ok(doc)
}

struct Case {
    name: &'static str,
    spec: Value,
    /// (plot, least number of <polyline> series, legend / axis texts that must appear)
    plots: Vec<(&'static str, usize, Vec<&'static str>)>,
}

/// A run past both criteria after its settling time (17 mph on 1.5-in staggered joints:
/// roll 8.2° peak to peak from 4.1 s, a wheel unloaded from 3.5 s).
fn violating() -> Value {
    json!({"kind":"simulate","model":"mcm","speed_mph":17,"duration_s":6,"track":{"cross_level_in":1.5}})
}

fn cases() -> Vec<Case> {
    vec![
        Case {
            name: "simulate",
            spec: json!({"kind":"simulate","model":"mcm","speed_mph":15,"duration_s":2,"initial":"unloaded","track":{"cross_level_in":0.75}}),
            plots: vec![
                (
                    "rock_angle",
                    2,
                    vec![
                        "θc [deg]",
                        "cross level [in]",
                        "configuration 2a",
                        "time t [s]",
                        "roll criterion: 6 ° peak to peak",
                        "settling 0–1.0 s (not judged)",
                    ],
                ),
                (
                    "wheel_loads",
                    2,
                    vec![
                        "right wheel R_r [% of static]",
                        "left wheel R_l [% of static]",
                        "criterion: 10 % of static",
                    ],
                ),
            ],
        },
        // Issue 16: where a run violates its criteria, the plots say when.
        Case {
            name: "simulate_violating",
            spec: violating(),
            plots: vec![
                ("rock_angle", 2, vec!["roll criterion first exceeded at "]),
                (
                    "wheel_loads",
                    2,
                    vec!["wheel-load criterion first exceeded at "],
                ),
            ],
        },
        Case {
            name: "sweep",
            spec: json!({"kind":"sweep","model":"mcm","speeds_mph":{"from":10,"to":20,"step":2},"duration_s":3}),
            plots: vec![
                (
                    "sweep",
                    2,
                    vec![
                        "max |θc|",
                        "θc peak to peak",
                        "criterion: 6 ° peak to peak",
                        "speed [mph]",
                        "rad/s",
                        "peak ",
                    ],
                ),
                (
                    "wheel_load",
                    1,
                    vec!["min wheel load", "criterion: 10 % of static", "% of static"],
                ),
            ],
        },
        Case {
            name: "steady_state",
            spec: json!({"kind":"sweep","model":"scm","mode":"steady_state","speeds_mph":{"from":10,"to":16,"step":3}}),
            plots: vec![
                // Issue 16: both branches, the criterion, the peak of either branch.
                (
                    "sweep",
                    4,
                    vec![
                        "max |θc| (up)",
                        "max |θc| (down)",
                        "θc peak to peak (down)",
                        "criterion: ",
                    ],
                ),
                (
                    "branches",
                    2,
                    vec!["up (increasing speed)", "down (decreasing speed)", "rad/s"],
                ),
                (
                    "wheel_load",
                    2,
                    vec!["min wheel load (up)", "min wheel load (down)"],
                ),
            ],
        },
        Case {
            name: "sensitivity",
            spec: json!({"kind":"sensitivity","model":"mcm","speeds_mph":{"from":12,"to":18,"step":2},"duration_s":3,"parameters":{"c_t":[400,800],"k":[35000]}}),
            plots: vec![
                (
                    "families",
                    4,
                    vec!["baseline", "c_t = 400", "c_t = 800", "k = 35000"],
                ),
                ("peak_change", 0, vec!["c_t = 400", "k = 35000", "[%]"]),
            ],
        },
        Case {
            name: "morris",
            spec: json!({"kind":"sensitivity","model":"mcm","speeds_mph":{"from":12,"to":18,"step":3},"duration_s":3,"morris":{"ranges":{"k":[30000,60000],"c_t":[0,600]},"trajectories":2,"levels":4,"seed":1}}),
            plots: vec![("morris", 0, vec!["μ*", "σ", "c_t", "k"])],
        },
        Case {
            name: "optimize",
            spec: json!({"kind":"optimize","model":"mcm","preset":"group1","method":"pattern_search","speeds_mph":{"from":12,"to":18,"step":3},"duration_s":3,"max_evaluations":6}),
            plots: vec![
                ("history", 1, vec!["best so far", "evaluation"]),
                (
                    "before_after",
                    2,
                    vec!["before (baseline)", "after (optimized"],
                ),
            ],
        },
        Case {
            name: "stochastic",
            spec: json!({"kind":"stochastic","model":"scm","speed_mph":17,"track_psd":{"h":0.05},"frequency":{"from_rad_s":0.05,"to_rad_s":25,"points":20}}),
            plots: vec![("psd", 1, vec!["PSD of θc", "ω [rad/s]", "17 mph"])],
        },
        Case {
            name: "stochastic_rms",
            spec: json!({"kind":"stochastic","model":"scm","speeds_mph":{"from":5,"to":20,"step":5},"track_psd":{"h":0.05}}),
            plots: vec![("rms_vs_speed", 1, vec!["RMS θc [deg]", "speed [mph]"])],
        },
        Case {
            name: "stochastic_optimize",
            spec: json!({"kind":"stochastic_optimize","model":"scm","speed_mph":17,"method":"rotating_coordinates","design":{"k":[20000,60000],"c_t":[0,800]},"max_evaluations":6}),
            plots: vec![
                (
                    "psd_before_after",
                    2,
                    vec!["before (baseline)", "after (optimized)"],
                ),
                ("history", 1, vec!["best so far"]),
            ],
        },
        Case {
            name: "fleet",
            spec: json!({"kind":"fleet","model":"mcm","speeds_mph":{"from":14,"to":18,"step":2},"duration_s":3,
                         "uncertain":{"f_t":{"dist":"uniform","low":6000,"high":10000}},"samples":4}),
            plots: vec![
                (
                    "exceedance",
                    2,
                    vec![
                        "roll > 6 ° peak to peak",
                        "wheel load < 10 % of static",
                        "95 % interval",
                        "highest risk",
                    ],
                ),
                (
                    "fleet_quantiles",
                    1,
                    vec![
                        "5–95 % of the fleet",
                        "median car",
                        "criterion: 6 ° peak to peak",
                    ],
                ),
            ],
        },
        Case {
            name: "sobol",
            spec: json!({"kind":"sobol","model":"mcm","speeds_mph":{"from":16,"to":18,"step":2},"duration_s":3,
                         "uncertain":{"f_t":{"dist":"uniform","low":6000,"high":10000},"k":{"dist":"uniform","low":40000,"high":50000}},
                         "base_samples":8,"bootstrap":20}),
            plots: vec![("sobol", 0, vec!["first order S", "total S_T", "f_t", "k"])],
        },
        Case {
            name: "monte_carlo",
            spec: json!({"kind":"monte_carlo","model":"scm","speed_mph":17,"realizations":4,"duration_s":40,"seed":1,"track_psd":{"h":1.0}}),
            plots: vec![(
                "psd_comparison",
                2,
                vec![
                    "Monte Carlo (4 realizations",
                    "statistical linearization",
                    "95 % interval",
                ],
            )],
        },
    ]
}

fn artifacts() -> std::path::PathBuf {
    let d = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/artifacts/plots");
    std::fs::create_dir_all(&d).expect("artifacts dir");
    d
}

#[tokio::test]
async fn every_plot_of_every_kind_is_a_valid_svg_with_its_series() {
    let s = TestServer::spawn().await;
    let mut ids = Vec::new();
    for c in cases() {
        ids.push(s.submit_ok(&c.spec).await);
    }
    for (c, id) in cases().into_iter().zip(ids) {
        let st = s.wait_terminal(&id, Duration::from_secs(60)).await;
        assert_eq!(st["status"], "succeeded", "{}: {st}", c.name);
        let listed: Vec<&str> = st["plots"]
            .as_array()
            .unwrap_or_else(|| panic!("{}: no plots list: {st}", c.name))
            .iter()
            .map(|p| p["name"].as_str().unwrap())
            .collect();
        let expected: Vec<&str> = c.plots.iter().map(|p| p.0).collect();
        assert_eq!(listed, expected, "{}", c.name);
        for (entry, (plot, min_lines, texts)) in
            st["plots"].as_array().unwrap().iter().zip(&c.plots)
        {
            let url = entry["url"].as_str().unwrap();
            assert_eq!(url, format!("/v1/studies/{id}/plots/{plot}.svg"));
            assert!(!entry["title"].as_str().unwrap().is_empty());
            let r = s.get(url).await;
            assert_eq!(r.status(), 200, "{} {plot}", c.name);
            assert_eq!(r.headers()["content-type"], "image/svg+xml");
            let svg = r.text().await.unwrap();
            // The SVG says which study it shows (a saved file keeps it).
            assert!(
                svg.contains(&format!(
                    "<title>{} study {id}: ",
                    st["kind"].as_str().unwrap()
                )),
                "{} {plot}: no title",
                c.name
            );
            std::fs::write(artifacts().join(format!("{}-{plot}.svg", c.name)), &svg).unwrap();
            let doc = parse_svg(&svg).unwrap_or_else(|e| panic!("{} {plot}: {e}", c.name));
            let lines = doc
                .descendants()
                .filter(|n| n.has_tag_name("polyline"))
                .count();
            assert!(
                lines >= *min_lines,
                "{} {plot}: {lines} polylines, want ≥ {min_lines}",
                c.name
            );
            // Text content with its entities decoded (or anywhere in the document, as in
            // an attribute).
            let text: Vec<&str> = doc.descendants().filter_map(|n| n.text()).collect();
            for t in texts {
                assert!(
                    text.iter().any(|x| x.contains(t)) || svg.contains(t),
                    "{} {plot}: no text {t:?}",
                    c.name
                );
            }
        }
    }
}

#[tokio::test]
async fn an_unknown_plot_is_404_and_an_unfinished_study_409() {
    let s = TestServer::spawn_with(crate::helpers::Options {
        workers: Some(1),
        // No quick lane: the quick study has to wait behind the long one.
        extra: vec!["--quick-slots".into(), "0".into()],
        ..Default::default()
    })
    .await;
    let quick = s
        .submit_ok(&json!({"kind":"simulate","model":"mcm","speed_mph":15,"duration_s":1}))
        .await;
    s.wait_terminal(&quick, Duration::from_secs(30)).await;
    for bad in ["sweep.svg", "nope.svg", "rock_angle.png", "rock_angle"] {
        let r = s.get(&format!("/v1/studies/{quick}/plots/{bad}")).await;
        assert_eq!(r.status(), 404, "{bad}");
        assert_eq!(r.headers()["content-type"], "application/problem+json");
        let p: Value = r.json().await.unwrap();
        assert!(
            p["type"].as_str().unwrap().ends_with("plot-not-found"),
            "{p}"
        );
        assert!(
            p["detail"].as_str().unwrap().contains("rock_angle.svg"),
            "{p}"
        );
    }
    let r = s
        .get("/v1/studies/00000000-0000-4000-8000-000000000000/plots/sweep.svg")
        .await;
    assert_eq!(r.status(), 404);
    let long = s.submit_ok(&long_spec()).await;
    let r = s.get(&format!("/v1/studies/{long}/plots/sweep.svg")).await;
    assert_eq!(r.status(), 409);
    let p: Value = r.json().await.unwrap();
    assert!(
        matches!(p["study_status"].as_str(), Some("queued" | "running")),
        "{p}"
    );
    let r = s
        .req(reqwest::Method::POST, &format!("/v1/studies/{long}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
}

#[test]
fn the_well_formedness_check_rejects_broken_documents() {
    assert!(parse_svg("<svg><g></g></svg>").is_ok());
    assert!(parse_svg("<svg><g></svg>").is_err());
    assert!(parse_svg("<html></html>").is_err());
    assert!(parse_svg("<svg a=\"1></svg>").is_err());
    assert!(parse_svg("<svg></svg><svg></svg>").is_err());
    assert!(parse_svg("<svg>&undefined;</svg>").is_err());
}
