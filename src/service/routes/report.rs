//! Self-contained HTML reports: `GET /v1/studies/{id}/report` and
//! `GET /v1/compare/report?ids=…`. One file with no external URL (plots are inline
//! SVG, the style sheet is inline, nothing is fetched), printable to PDF from a browser
//! (print CSS), naming the rockstudy version and the date.

use std::collections::HashMap;
use std::fmt::Write;

use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use serde_json::Value;

use crate::service::downloads::filename;
use crate::service::lookup::find;
use crate::service::plots::names_for_spec;
use crate::service::problem::ApiError;
use crate::service::routes::compare::{comparison, overlay_svg, rows_of};
use crate::service::routes::summary::{summarize, Summary, Verdict};
use crate::service::store::{Status, StudyRow};
use crate::service::AppState;

/// The report's own Content-Security-Policy: nothing may be loaded at all.
const REPORT_CSP: &str = "default-src 'none'; style-src 'unsafe-inline'; img-src data:";

const STYLE: &str = "body{font:14px/1.45 system-ui,sans-serif;color:#1b1f24;margin:24px auto;max-width:1000px;padding:0 16px}\
h1{font-size:22px;margin:0 0 4px}h2{font-size:18px;margin:24px 0 8px;border-bottom:1px solid #ccd}\
h3{font-size:15px;margin:16px 0 6px}table{border-collapse:collapse;margin:6px 0}\
td,th{border:1px solid #ccd;padding:3px 8px;text-align:left;vertical-align:top}th{background:#f1f3f7}\
td.num{text-align:right;font-variant-numeric:tabular-nums}.pass{color:#0a6b2a;font-weight:600}\
.fail{color:#b3261e;font-weight:600}.unknown{color:#7a5b00;font-weight:600}.muted{color:#667}\
pre{background:#f6f8fa;border:1px solid #dde;padding:8px;white-space:pre-wrap;font-size:12px}\
figure{margin:12px 0;page-break-inside:avoid}figure svg{max-width:100%;height:auto}\
figcaption{color:#445;font-size:13px}\
@media print{body{margin:0;max-width:none;font-size:11px}h2{page-break-after:avoid}\
pre{font-size:9px}section.study{page-break-before:always}section.study:first-of-type{page-break-before:auto}}";

/// `s` escaped for HTML text and attribute values.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// An SVG made fit to inline in HTML: the XML prologue and the namespace declarations
/// (URIs that name, not fetch, but a report holds no URL at all) are dropped; HTML
/// puts `<svg>` in the SVG namespace by itself.
pub fn inline_svg(svg: &str) -> String {
    let s = match svg.find("<svg") {
        Some(i) => &svg[i..],
        None => svg,
    };
    s.replace(" xmlns=\"http://www.w3.org/2000/svg\"", "")
        .replace(" xmlns:xlink=\"http://www.w3.org/1999/xlink\"", "")
        .replace("http://", "")
        .replace("https://", "")
}

fn value_text(v: &Value) -> String {
    match v {
        Value::Number(n) => match n.as_f64() {
            Some(x) if n.is_f64() => {
                if x != 0.0 && (x.abs() >= 1e6 || x.abs() < 1e-3) {
                    format!("{x:.4e}")
                } else {
                    format!("{}", (x * 1e4).round() / 1e4)
                }
            }
            _ => n.to_string(),
        },
        Value::String(s) => s.clone(),
        Value::Null => "—".into(),
        Value::Array(a) => a.iter().map(value_text).collect::<Vec<_>>().join(" – "),
        other => other.to_string(),
    }
}

fn verdict_html(v: &Verdict, yes: &str, no: &str) -> String {
    let (class, word) = match v.ok {
        Some(true) => ("pass", yes),
        Some(false) => ("fail", no),
        None => ("unknown", "unknown"),
    };
    format!(
        "<span class=\"{class}\">{word}</span> <span class=\"muted\">{}</span>",
        esc(&v.detail)
    )
}

fn leaves_table(out: &mut String, title: &str, v: &Value) {
    let mut rows = Vec::new();
    flatten(v, "", &mut rows);
    if rows.is_empty() {
        return;
    }
    let _ = write!(out, "<h3>{}</h3><table>", esc(title));
    for (k, v) in rows {
        let _ = write!(
            out,
            "<tr><th>{}</th><td class=\"num\">{}</td></tr>",
            esc(&k),
            esc(&v)
        );
    }
    out.push_str("</table>");
}

fn flatten(v: &Value, path: &str, out: &mut Vec<(String, String)>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                flatten(x, &p, out);
            }
        }
        Value::Array(a) if a.len() > 16 => out.push((path.into(), format!("[{} values]", a.len()))),
        other => out.push((path.into(), value_text(other))),
    }
}

/// The sections every report of a study has.
fn study_section(out: &mut String, s: &Summary, stored_spec: &str, plots: &[(String, String)]) {
    let title = match &s.name {
        Some(n) => format!("{n} — {} {}", s.kind, s.id),
        None => format!("{} {}", s.kind, s.id),
    };
    let _ = write!(
        out,
        "<section class=\"study\" data-study=\"{}\"><h2>{}</h2>",
        esc(&s.id),
        esc(&title)
    );
    let _ = write!(
        out,
        "<table><tr><th>id</th><td>{}</td></tr><tr><th>kind</th><td>{}</td></tr>\
         <tr><th>status</th><td>{}</td></tr><tr><th>submitted</th><td>{}</td></tr>",
        esc(&s.id),
        esc(&s.kind),
        esc(s.status.as_str()),
        esc(&s.created_at)
    );
    if !s.tags.is_empty() {
        let _ = write!(
            out,
            "<tr><th>tags</th><td>{}</td></tr>",
            esc(&s.tags.join(", "))
        );
    }
    if let Some(n) = &s.notes {
        let _ = write!(out, "<tr><th>notes</th><td>{}</td></tr>", esc(n));
    }
    out.push_str("</table>");
    let _ = write!(
        out,
        "<h3>Verdicts</h3><table><tr><th>criteria</th><td>{}</td></tr>\
         <tr><th>numerics</th><td>{}</td></tr></table>",
        verdict_html(&s.criteria, "pass", "FAIL"),
        verdict_html(&s.numerics, "converged", "NOT converged")
    );
    if !s.key_numbers.is_empty() {
        out.push_str("<h3>Key numbers</h3><table>");
        for k in &s.key_numbers {
            let _ = write!(
                out,
                "<tr><th>{}</th><td class=\"num\">{}</td></tr>",
                esc(&k.label),
                esc(&value_text(&k.value))
            );
        }
        out.push_str("</table>");
    }
    for (name, svg) in plots {
        let _ = write!(
            out,
            "<figure data-plot=\"{}\">{}<figcaption>{}</figcaption></figure>",
            esc(name),
            inline_svg(svg),
            esc(name)
        );
    }
    out.push_str("<h3>Inputs (effective, every default spelled out)</h3>");
    for part in ["vehicle", "track", "solver", "criteria", "initial"] {
        if let Some(v) = s.inputs.get(part).filter(|v| !v.is_null()) {
            leaves_table(out, part, v);
        }
    }
    if let Value::Object(m) = &s.inputs {
        let rest: serde_json::Map<String, Value> = m
            .iter()
            .filter(|(k, _)| {
                !["vehicle", "track", "solver", "criteria", "initial"].contains(&k.as_str())
            })
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        leaves_table(out, "study", &Value::Object(rest));
    }
    let pretty = serde_json::from_str::<Value>(stored_spec)
        .ok()
        .and_then(|v| serde_json::to_string_pretty(&v).ok())
        .unwrap_or_else(|| stored_spec.to_string());
    let _ = write!(
        out,
        "<h3>Spec as submitted</h3><pre class=\"spec\">{}</pre></section>",
        esc(&pretty)
    );
}

fn page(title: &str, body: &str) -> String {
    format!(
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\
         <style>{STYLE}</style></head><body><header><h1>{t}</h1><p class=\"muted\">rockstudy {v} · \
         report generated {d} (UTC)</p></header>{body}</body></html>\n",
        t = esc(title),
        v = env!("CARGO_PKG_VERSION"),
        d = crate::service::store::now(),
    )
}

/// The SVGs of a succeeded study's plots, drawn (and cached) by the plot handler.
async fn study_plots(state: &AppState, row: &StudyRow) -> Result<Vec<(String, String)>, ApiError> {
    if row.status != Status::Succeeded {
        return Ok(Vec::new());
    }
    let spec: Value = serde_json::from_str(&row.spec)
        .map_err(|e| ApiError::Internal(format!("stored spec: {e}")))?;
    let mut out = Vec::new();
    for name in names_for_spec(&spec) {
        let resp = crate::service::plots::plot(
            State(state.clone()),
            Path((row.id.clone(), format!("{name}.svg"))),
        )
        .await?;
        let bytes = axum::body::to_bytes(resp.into_body(), usize::MAX)
            .await
            .map_err(|e| ApiError::Internal(format!("plot body: {e}")))?;
        out.push((
            name.to_string(),
            String::from_utf8_lossy(&bytes).into_owned(),
        ));
    }
    Ok(out)
}

fn html_response(html: String, file: &str) -> Response {
    let mut resp = html.into_response();
    let h = resp.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/html; charset=utf-8"),
    );
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(REPORT_CSP),
    );
    if let Ok(v) = HeaderValue::from_str(&format!("inline; filename=\"{file}\"")) {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    resp
}

/// GET /v1/studies/{id}/report
pub async fn study_report(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let row = find(&state, &id).await?;
    let summary = summarize(&state, &row).await?;
    let plots = study_plots(&state, &row).await?;
    let mut body = String::new();
    study_section(&mut body, &summary, &row.spec, &plots);
    let title = format!(
        "rockstudy report: {}",
        row.name.clone().unwrap_or_else(|| format!(
            "{} {}",
            row.kind,
            &row.id[..8.min(row.id.len())]
        ))
    );
    let file = filename(row.name.as_deref(), &row.kind, &row.id, "report.html");
    Ok(html_response(page(&title, &body), &file))
}

/// GET /v1/compare/report?ids=A,B[,…]
pub async fn compare_report(
    State(state): State<AppState>,
    query: Result<Query<HashMap<String, String>>, QueryRejection>,
) -> Result<Response, ApiError> {
    let rows = rows_of(&state, query, 2).await?;
    let c = comparison(&state, &rows).await?;
    let mut body = String::new();
    body.push_str("<h2>Studies</h2><table><tr><th>quantity</th>");
    for s in &c.studies {
        let _ = write!(body, "<th>{}</th>", esc(&s.label()));
    }
    body.push_str("</tr><tr><th>kind</th>");
    for s in &c.studies {
        let _ = write!(body, "<td>{}</td>", esc(&s.kind));
    }
    body.push_str("</tr><tr><th>criteria</th>");
    for s in &c.studies {
        let _ = write!(
            body,
            "<td>{}</td>",
            verdict_html(&s.criteria, "pass", "FAIL")
        );
    }
    body.push_str("</tr><tr><th>numerics</th>");
    for s in &c.studies {
        let _ = write!(
            body,
            "<td>{}</td>",
            verdict_html(&s.numerics, "converged", "NOT converged")
        );
    }
    body.push_str("</tr>");
    let mut labels: Vec<&str> = Vec::new();
    for s in &c.studies {
        for k in &s.key_numbers {
            if !labels.contains(&k.label.as_str()) {
                labels.push(&k.label);
            }
        }
    }
    for l in labels {
        let _ = write!(body, "<tr><th>{}</th>", esc(l));
        for s in &c.studies {
            let v = s
                .key_numbers
                .iter()
                .find(|k| k.label == l)
                .map(|k| value_text(&k.value));
            let _ = write!(
                body,
                "<td class=\"num\">{}</td>",
                esc(&v.unwrap_or_else(|| "—".into()))
            );
        }
        body.push_str("</tr>");
    }
    body.push_str("</table><h2>Parameter differences</h2>");
    if c.differences.is_empty() {
        body.push_str("<p>The effective specs are the same.</p>");
    } else {
        body.push_str("<table class=\"differences\"><tr><th>parameter</th>");
        for s in &c.studies {
            let _ = write!(body, "<th>{}</th>", esc(&s.label()));
        }
        body.push_str("</tr>");
        for d in &c.differences {
            let _ = write!(body, "<tr><th>{}</th>", esc(&d.path));
            for v in &d.values {
                let _ = write!(body, "<td class=\"num\">{}</td>", esc(&value_text(v)));
            }
            body.push_str("</tr>");
        }
        body.push_str("</table>");
    }
    for p in &c.plots {
        let svg = overlay_svg(&state, &rows, &p.name).await?;
        let _ = write!(
            body,
            "<figure data-plot=\"compare-{}\">{}<figcaption>{}</figcaption></figure>",
            esc(&p.name),
            inline_svg(&svg),
            esc(&p.title)
        );
    }
    for (row, s) in rows.iter().zip(&c.studies) {
        let plots = study_plots(&state, row).await?;
        study_section(&mut body, s, &row.spec, &plots);
    }
    let shorts: Vec<String> = rows
        .iter()
        .map(|r| r.id.chars().take(8).collect())
        .collect();
    let title = format!(
        "rockstudy comparison: {}",
        c.studies
            .iter()
            .map(Summary::label)
            .collect::<Vec<_>>()
            .join(" vs ")
    );
    let file = format!("compare-{}-report.html", shorts.join("-"));
    Ok(html_response(page(&title, &body), &file))
}
