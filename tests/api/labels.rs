//! Issue 16: studies named, tagged and annotated (stored, listed, filtered, patched),
//! found by a unique id prefix, and offering a CSV download only when they have a table.

use std::time::Duration;

use reqwest::Method;
use serde_json::{json, Value};

use crate::helpers::{quick_spec, TestServer};

fn with_labels(mut spec: Value, labels: Value) -> Value {
    for (k, v) in labels.as_object().unwrap() {
        spec[k] = v.clone();
    }
    spec
}

fn ids(page: &Value) -> Vec<String> {
    page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["id"].as_str().unwrap().to_string())
        .collect()
}

#[tokio::test]
async fn labels_are_stored_listed_filtered_and_patched() {
    let s = TestServer::spawn().await;
    let base = s
        .submit_ok(&with_labels(
            quick_spec(),
            json!({"name": "Baseline car", "tags": ["review", "group1"], "notes": "as built"}),
        ))
        .await;
    let cand = s
        .submit_ok(&with_labels(
            quick_spec(),
            json!({"name": "Group-1 optimum", "tags": ["review"]}),
        ))
        .await;
    let plain = s.submit_ok(&quick_spec()).await;

    let v = s.study(&base).await;
    assert_eq!(v["name"], "Baseline car");
    assert_eq!(v["tags"], json!(["review", "group1"]));
    assert_eq!(v["notes"], "as built");
    assert!(
        v["spec"].get("name").is_none(),
        "labels are not part of the spec: {}",
        v["spec"]
    );
    let p = s.study(&plain).await;
    assert_eq!(
        (p["name"].clone(), p["tags"].clone()),
        (Value::Null, json!([]))
    );

    // Lists carry the labels; name matches a substring (any case), tag a whole tag.
    let all = s.get_json("/v1/studies").await;
    assert_eq!(all["items"][2]["name"], "Baseline car");
    assert_eq!(
        ids(&s.get_json("/v1/studies?name=BASELINE").await),
        vec![base.clone()]
    );
    assert_eq!(
        ids(&s.get_json("/v1/studies?tag=review").await),
        vec![cand.clone(), base.clone()]
    );
    assert_eq!(
        ids(&s.get_json("/v1/studies?tag=group1").await),
        vec![base.clone()]
    );
    assert!(
        ids(&s.get_json("/v1/studies?tag=group").await).is_empty(),
        "a tag matches whole"
    );
    assert!(
        ids(&s.get_json("/v1/studies?name=%25").await).is_empty(),
        "% is no wildcard"
    );
    assert_eq!(
        ids(&s.get_json("/v1/studies?name=opt&tag=review").await),
        vec![cand.clone()]
    );
    let r = s
        .get(&format!("/v1/studies?name={}", "x".repeat(201)))
        .await;
    assert_eq!(r.status(), 400);

    // PATCH: a merge-patch of the labels only.
    let (st, v) = s
        .patch(
            &format!("/v1/studies/{plain}"),
            &json!({"name": "Third", "tags": ["late"]}),
        )
        .await;
    assert_eq!(st, 200, "{v}");
    assert_eq!(
        (v["name"].clone(), v["tags"].clone()),
        (json!("Third"), json!(["late"]))
    );
    let (st, v) = s
        .patch(&format!("/v1/studies/{plain}"), &json!({"name": null}))
        .await;
    assert_eq!(st, 200, "{v}");
    assert_eq!(
        (v["name"].clone(), v["tags"].clone()),
        (Value::Null, json!(["late"]))
    );
    let (st, v) = s
        .patch(
            &format!("/v1/studies/{plain}"),
            &json!({"speed_mph": 20, "notes": "x"}),
        )
        .await;
    assert_eq!(st, 422, "{v}");
    assert_eq!(v["errors"][0]["field"], "speed_mph");
    assert_eq!(
        s.study(&plain).await["notes"],
        Value::Null,
        "nothing changed"
    );
    let (st, _) = s
        .patch(
            "/v1/studies/00000000-0000-4000-8000-000000000000",
            &json!({"name": "x"}),
        )
        .await;
    assert_eq!(st, 404);
}

#[tokio::test]
async fn bad_labels_are_422_naming_each_field_and_its_range_with_the_spec_errors() {
    let s = TestServer::spawn().await;
    let spec = json!({"kind": "simulate", "speed_mph": -1,
        "name": "n".repeat(201), "tags": vec!["t"; 21], "notes": "x".repeat(10_001)});
    let r = s.submit(&spec).await;
    assert_eq!(r.status(), 422);
    assert_eq!(
        r.headers()["content-type"].to_str().unwrap(),
        "application/problem+json"
    );
    let p: Value = r.json().await.unwrap();
    let errs: Vec<(String, String)> = p["errors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["field"].as_str().unwrap().into(),
                e["message"].as_str().unwrap().into(),
            )
        })
        .collect();
    let fields: Vec<&str> = errs.iter().map(|e| e.0.as_str()).collect();
    assert_eq!(fields, vec!["name", "tags", "notes", "speed_mph"], "{p}");
    assert!(errs[0].1.contains("200"), "{}", errs[0].1);
    assert!(errs[1].1.contains("20"), "{}", errs[1].1);
    assert!(errs[2].1.contains("10000"), "{}", errs[2].1);
    let r = s
        .submit(&json!({"kind": "simulate", "speed_mph": 15, "tags": ["ok", "y".repeat(41)]}))
        .await;
    assert_eq!(r.status(), 422);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["errors"][0]["field"], "tags[1]");
    assert!(s.get_json("/v1/studies").await["items"]
        .as_array()
        .unwrap()
        .is_empty());
}

/// Bug 9: the 8-character ids the dashboard shows name their study in every route.
#[tokio::test]
async fn every_study_route_accepts_a_unique_id_prefix() {
    let s = TestServer::spawn().await;
    let id = s.submit_ok(&quick_spec()).await;
    s.wait_terminal(&id, Duration::from_secs(30)).await;
    let short = &id[..8];
    for path in [
        format!("/v1/studies/{short}"),
        format!("/v1/studies/{}", &id[..13]),
        format!("/v1/studies/{}", short.to_uppercase()),
        format!("/v1/studies/{short}/result"),
        format!("/v1/studies/{short}/result?format=csv"),
        format!("/v1/studies/{short}/events"),
        format!("/v1/studies/{short}/chunks"),
        format!("/v1/studies/{short}/plots/rock_angle.svg"),
        format!("/v1/studies/{short}/report"),
    ] {
        let r = s.get(&path).await;
        assert_eq!(r.status(), 200, "GET {path}");
    }
    assert_eq!(
        s.study(short).await["id"],
        id.as_str(),
        "the full id is answered"
    );
    for bad in [&id[..7], "zzzzzzzz", "ffffffff"] {
        let r = s.get(&format!("/v1/studies/{bad}")).await;
        assert_eq!(r.status(), 404, "{bad}");
    }
    let r = s
        .req(Method::POST, &format!("/v1/studies/{short}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let r = s
        .req(Method::DELETE, &format!("/v1/studies/{short}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    assert_eq!(s.get(&format!("/v1/studies/{id}")).await.status(), 404);
}

/// Two studies whose ids share their first 8 characters (ids rewritten in the database
/// under the server): the shared prefix is 409 problem+json, a longer one finds each.
#[tokio::test]
async fn an_ambiguous_prefix_is_409_naming_the_id() {
    let s = TestServer::spawn().await;
    let a = s.submit_ok(&quick_spec()).await;
    let b = s
        .submit_ok(&json!({"kind":"simulate","model":"mcm","speed_mph":16,"duration_s":2}))
        .await;
    for id in [&a, &b] {
        s.wait_terminal(id, Duration::from_secs(30)).await;
    }
    let db = s.dir.path().join("rockstudy.db");
    let opts = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(&db)
        .foreign_keys(false);
    let pool = sqlx::SqlitePool::connect_with(opts).await.unwrap();
    let (na, nb) = (
        "abcdef01-1111-4000-8000-000000000000",
        "abcdef01-2222-4000-8000-000000000000",
    );
    for (old, new) in [(&a, na), (&b, nb)] {
        for q in [
            "UPDATE studies SET id = $1 WHERE id = $2",
            "UPDATE results SET study_id = $1 WHERE study_id = $2",
            "UPDATE chunks SET study_id = $1 WHERE study_id = $2",
            "UPDATE batches SET study_id = $1 WHERE study_id = $2",
        ] {
            sqlx::query(q)
                .bind(new)
                .bind(old)
                .execute(&pool)
                .await
                .unwrap();
        }
    }
    pool.close().await;
    let r = s.get("/v1/studies/abcdef01").await;
    assert_eq!(r.status(), 409);
    assert_eq!(
        r.headers()["content-type"].to_str().unwrap(),
        "application/problem+json"
    );
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["errors"][0]["field"], "id", "{p}");
    assert!(p["detail"].as_str().unwrap().contains(na), "{p}");
    assert_eq!(s.study("abcdef01-1").await["id"], na);
    assert_eq!(s.study("abcdef01-2222").await["id"], nb);
}

/// Bug 4: `downloads.csv` says whether `result?format=csv` has a table, for every kind.
#[tokio::test]
async fn the_csv_download_is_offered_exactly_when_the_result_has_a_table() {
    let s = TestServer::spawn().await;
    let specs = [
        json!({"kind":"simulate","model":"mcm","speed_mph":15,"duration_s":1}),
        json!({"kind":"simulate","model":"mcm","speed_mph":15,"duration_s":1,"time_series":false}),
        json!({"kind":"sweep","model":"scm","speeds_mph":{"from":10,"to":11,"step":1},"duration_s":2}),
        json!({"kind":"sensitivity","parameters":{"c_t":[400]},"speeds_mph":{"from":10,"to":11,"step":1},"duration_s":2}),
        json!({"kind":"optimize","preset":"group1","max_evaluations":3,"speeds_mph":{"from":10,"to":11,"step":1},"duration_s":2}),
        json!({"kind":"stochastic","speed_mph":17}),
        json!({"kind":"stochastic","speeds_mph":{"from":10,"to":12,"step":1}}),
        json!({"kind":"monte_carlo","speed_mph":17,"realizations":2,"seed":1}),
    ];
    let mut ids = Vec::new();
    for spec in &specs {
        ids.push(s.submit_ok(spec).await);
    }
    for (id, spec) in ids.iter().zip(&specs) {
        let st = s.wait_terminal(id, Duration::from_secs(120)).await;
        assert_eq!(st["status"], "succeeded", "{spec}: {st}");
        let offered = st["downloads"]["csv"].as_bool().expect("downloads.csv");
        assert_eq!(st["downloads"]["json"], true);
        let r = s.get(&format!("/v1/studies/{id}/result?format=csv")).await;
        let status = r.status().as_u16();
        let disposition = r
            .headers()
            .get("content-disposition")
            .map(|v| v.to_str().unwrap().to_string());
        let body = r.text().await.unwrap();
        let has_table = status == 200 && body.lines().count() >= 2;
        assert_eq!(
            offered, has_table,
            "{spec}: csv offered {offered}, GET gave {status} {body:.80}"
        );
        if has_table {
            let want = format!("{}-{}.csv", spec["kind"].as_str().unwrap(), &id[..8]);
            assert!(
                disposition.as_deref().is_some_and(|d| d.contains(&want)),
                "{disposition:?} does not name {want}"
            );
        }
    }
    // Named studies download under their name.
    let id = s
        .submit_ok(&with_labels(quick_spec(), json!({"name": "Baseline / A"})))
        .await;
    s.wait_terminal(&id, Duration::from_secs(30)).await;
    let r = s.get(&format!("/v1/studies/{id}/result?format=csv")).await;
    let d = r.headers()["content-disposition"]
        .to_str()
        .unwrap()
        .to_string();
    assert!(d.contains(&format!("Baseline___A-{}.csv", &id[..8])), "{d}");
}
