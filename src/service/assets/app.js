// rockstudy design-review dashboard: plain JS, no dependencies, no network beyond this
// service. See docs/DASHBOARD.md.
"use strict";

(function () {
  // ------------------------------------------------------------ error capture
  // Every uncaught error, rejected promise or console.error lands in #errors, so the
  // browser test (and a reviewer) sees it.
  const errorsEl = () => document.getElementById("errors");
  function recordError(msg) {
    const el = errorsEl();
    if (!el) return;
    el.hidden = false;
    const line = document.createElement("div");
    line.className = "js-error";
    line.textContent = String(msg);
    el.appendChild(line);
    document.body.setAttribute("data-js-errors", String(el.children.length));
  }
  window.addEventListener("error", (e) => {
    recordError("error: " + (e.message || e.type) + (e.filename ? " (" + e.filename + ":" + e.lineno + ")" : ""));
  }, true);
  window.addEventListener("unhandledrejection", (e) => {
    recordError("unhandled rejection: " + (e.reason && e.reason.stack ? e.reason.stack : e.reason));
  });
  const origConsoleError = console.error.bind(console);
  console.error = function (...args) {
    recordError("console.error: " + args.map(String).join(" "));
    origConsoleError(...args);
  };

  // ------------------------------------------------------------ helpers
  const $ = (id) => document.getElementById(id);
  const TOKEN_KEY = "rockstudy-token";
  const token = () => sessionStorage.getItem(TOKEN_KEY) || "";
  function authHeaders(extra) {
    const h = Object.assign({}, extra || {});
    const t = token();
    if (t) h["Authorization"] = "Bearer " + t;
    return h;
  }
  async function api(path, opts) {
    const o = Object.assign({}, opts || {});
    o.headers = authHeaders(o.headers);
    const r = await fetch(path, o);
    const ct = r.headers.get("content-type") || "";
    const body = ct.includes("json") ? await r.json() : await r.text();
    return { ok: r.ok, status: r.status, body };
  }
  function el(tag, attrs, ...children) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v === undefined || v === null) continue;
      if (k === "class") e.className = v;
      else if (k === "text") e.textContent = v;
      else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
      else e.setAttribute(k, v);
    }
    for (const c of children) {
      if (c === null || c === undefined) continue;
      e.appendChild(typeof c === "string" ? document.createTextNode(c) : c);
    }
    return e;
  }
  const fmt = (v, d) => (typeof v === "number" && isFinite(v) ? v.toFixed(d === undefined ? 3 : d) : (v === undefined || v === null ? "—" : String(v)));
  const shortId = (id) => id.slice(0, 8);
  function problemText(p) {
    if (p && typeof p === "object") return (p.title ? p.title + ": " : "") + (p.detail || "");
    return String(p);
  }

  // ------------------------------------------------------------ token
  function initToken() {
    $("token").value = token();
    $("token-form").addEventListener("submit", (e) => {
      e.preventDefault();
      const t = $("token").value.trim();
      if (t) sessionStorage.setItem(TOKEN_KEY, t); else sessionStorage.removeItem(TOKEN_KEY);
      refreshList();
    });
    $("token-clear").addEventListener("click", () => {
      sessionStorage.removeItem(TOKEN_KEY);
      $("token").value = "";
      refreshList();
    });
  }

  // ------------------------------------------------------------ SSE over fetch
  // EventSource cannot send an Authorization header, so the stream is read with fetch.
  const streams = new Map(); // id -> AbortController
  function watch(id, onEvent) {
    if (streams.has(id)) return;
    const ctl = new AbortController();
    streams.set(id, ctl);
    (async () => {
      try {
        const r = await fetch("/v1/studies/" + id + "/events", { headers: authHeaders({ Accept: "text/event-stream" }), signal: ctl.signal });
        if (!r.ok || !r.body) return;
        const reader = r.body.getReader();
        const dec = new TextDecoder();
        let buf = "";
        for (;;) {
          const { value, done } = await reader.read();
          if (done) break;
          buf += dec.decode(value, { stream: true });
          let i;
          while ((i = buf.search(/\r?\n\r?\n/)) >= 0) {
            const chunk = buf.slice(0, i);
            buf = buf.slice(i).replace(/^\r?\n\r?\n/, "");
            let ev = "message", data = "";
            for (const line of chunk.split(/\r?\n/)) {
              if (line.startsWith("event:")) ev = line.slice(6).trim();
              else if (line.startsWith("data:")) data += line.slice(5).trim();
            }
            let parsed = data;
            try { parsed = JSON.parse(data); } catch (_) { /* plain text */ }
            onEvent(ev, parsed);
          }
        }
      } catch (e) {
        if (e.name !== "AbortError") console.warn("event stream", id, e);
      } finally {
        streams.delete(id);
      }
    })();
  }
  function unwatchAll(except) {
    for (const [id, ctl] of streams) if (id !== except) { ctl.abort(); streams.delete(id); }
  }

  // ------------------------------------------------------------ list
  let selected = null;
  async function refreshList() {
    const q = new URLSearchParams({ limit: "100" });
    if ($("filter-status").value) q.set("status", $("filter-status").value);
    if ($("filter-kind").value) q.set("kind", $("filter-kind").value);
    const r = await api("/v1/studies?" + q);
    const tbody = $("studies").querySelector("tbody");
    tbody.textContent = "";
    if (!r.ok) {
      $("list-empty").hidden = false;
      $("list-empty").textContent = r.status === 401 ? "Unauthorized: paste the service's bearer token above." : problemText(r.body);
      return;
    }
    const items = r.body.items || [];
    $("list-empty").hidden = items.length > 0;
    $("list-empty").textContent = "No studies match.";
    unwatchAll(selected);
    for (const s of items) {
      const prog = el("progress", { max: String(Math.max(1, s.progress.total)), value: String(s.progress.done) });
      const progText = el("span", { class: "muted", text: " " + s.progress.done + "/" + s.progress.total });
      const status = el("span", { class: "status " + s.status, text: s.status });
      const tr = el("tr", { "data-id": s.id, "data-status": s.status, class: s.id === selected ? "selected" : null, onclick: () => openStudy(s.id) },
        el("td", {}, el("code", { text: shortId(s.id), title: s.id })),
        el("td", { text: s.kind }),
        el("td", {}, status),
        el("td", {}, prog, progText),
        el("td", { text: (s.created_at || "").replace("T", " ").replace(/\.\d+/, "").replace("Z", "") }));
      tbody.appendChild(tr);
      if (s.status === "queued" || s.status === "running") {
        let live = 0;
        watch(s.id, (ev, d) => {
          tr.setAttribute("data-live-events", String(++live));
          if (ev === "progress" || ev === "state") {
            const p = d.progress || d;
            if (typeof p.done === "number") {
              prog.max = Math.max(1, p.total); prog.value = p.done;
              progText.textContent = " " + p.done + "/" + p.total;
            }
            if (d.status) { status.textContent = d.status; status.className = "status " + d.status; tr.setAttribute("data-status", d.status); }
          }
        });
      }
    }
  }

  // ------------------------------------------------------------ study view
  async function loadImage(img, url) {
    if (!token()) { img.src = url; return; }
    const r = await fetch(url, { headers: authHeaders() });
    if (!r.ok) { img.alt = "plot unavailable (" + r.status + ")"; img.dispatchEvent(new Event("error")); return; }
    img.src = URL.createObjectURL(await r.blob());
  }
  function download(a, url, filename) {
    a.href = url;
    a.setAttribute("download", filename);
    a.addEventListener("click", async (e) => {
      if (!token()) return; // plain link works without auth
      e.preventDefault();
      const r = await fetch(url, { headers: authHeaders() });
      if (!r.ok) { recordError("download " + url + ": " + r.status); return; }
      const obj = URL.createObjectURL(await r.blob());
      const tmp = el("a", { href: obj, download: filename });
      document.body.appendChild(tmp); tmp.click(); tmp.remove();
      setTimeout(() => URL.revokeObjectURL(obj), 10000);
    });
    return a;
  }

  function table(headers, rows, numericFrom) {
    const nf = numericFrom === undefined ? 1 : numericFrom;
    return el("table", {},
      el("thead", {}, el("tr", {}, ...headers.map((h, i) => el("th", { class: i >= nf ? "num" : null, text: h })))),
      el("tbody", {}, ...rows.map((r) => el("tr", {}, ...r.map((c, i) => el("td", { class: i >= nf ? "num" : null, text: c }))))));
  }

  function keyNumbers(kind, r) {
    const rows = [];
    const add = (k, v) => rows.push([k, v]);
    if (kind === "simulate") {
      add("max |θc| [deg]", fmt(r.max_abs_rock_angle_deg));
      add("peak-to-peak θc [deg]", fmt(r.peak_to_peak_rock_angle_deg));
      add("speed [mph]", fmt(r.speed_mph, 1));
      add("min wheel-load fraction", fmt(r.min_wheel_load_fraction));
      add("wheel lift", r.wheel_lift ? "yes (" + r.wheel_lift_count + "×)" : "no");
      if (r.criteria) add("criteria (after " + fmt(r.criteria.settle_s, 1) + " s)", r.criteria.pass ? "pass" : "fail");
      if (r.numerics && typeof r.numerics.error_estimate === "number")
        add("numerics", (r.numerics.converged ? "converged" : "NOT converged") + ", error estimate " + fmt(100 * r.numerics.error_estimate, 3) + " %");
    } else if (kind === "sweep") {
      if (r.peak) {
        add("peak max |θc| [deg]", fmt(r.peak.max_abs_rock_angle_deg));
        add("at speed [mph]", fmt(r.peak.speed_mph, 1));
        add("ω at peak [rad/s]", fmt(r.peak.omega_rad_s));
      }
      add("mode", r.mode);
      if (r.hysteresis_mph) add("hysteresis [mph]", r.hysteresis_mph.map((v) => fmt(v, 1)).join(" – "));
      if (r.jumps) add("jumps", String(r.jumps.length));
      if (r.numerics) add("numerics", (r.numerics.converged ? "all " + r.numerics.points + " points converged" : r.numerics.not_converged + " of " + r.numerics.points + " points NOT converged"));
    } else if (kind === "sensitivity") {
      if (r.baseline && r.baseline.peak) {
        add("baseline peak [deg]", fmt(r.baseline.peak.max_abs_rock_angle_deg));
        add("at speed [mph]", fmt(r.baseline.peak.speed_mph, 1));
      }
      const best = (r.rows || []).reduce((b, x) => (b === null || x.change_pct < b.change_pct ? x : b), null);
      if (best) add("largest reduction", best.parameter + " = " + best.value + ": " + fmt(best.change_pct, 1) + " %");
    } else if (kind === "optimize" || kind === "stochastic_optimize") {
      add("reduction [%]", fmt(r.reduction_pct, 1));
      add("best objective", fmt(r.best && r.best.objective, 5));
      add("baseline objective", fmt(r.baseline_objective, 5));
      add("evaluations", String(r.evaluations));
      if (r.stopped) add("stopped", r.stopped);
      if (r.after && r.after.length) {
        const pk = r.after.reduce((b, p) => (b === null || p.max_abs_rock_angle_deg > b.max_abs_rock_angle_deg ? p : b), null);
        add("optimized peak [deg] at [mph]", fmt(pk.max_abs_rock_angle_deg) + " at " + fmt(pk.speed_mph, 1));
      }
    } else if (kind === "stochastic") {
      if (r.points) {
        const pk = r.points.reduce((b, p) => (b === null || p.rms_rock_angle_deg > b.rms_rock_angle_deg ? p : b), null);
        if (pk) { add("max RMS θc [deg]", fmt(pk.rms_rock_angle_deg)); add("at speed [mph]", fmt(pk.speed_mph, 1)); }
      } else {
        add("RMS θc [deg]", fmt(r.rms_rock_angle_deg));
        add("speed [mph]", fmt(r.speed_mph, 1));
        if (r.peak) add("PSD peak ω [rad/s]", fmt(r.peak.omega_rad_s));
        if (r.probability) add("P(wheel lift)", fmt(r.probability.wheel_lift));
      }
    } else if (kind === "monte_carlo") {
      const rms = r.rms_rock_angle_rad || {};
      if (rms.monte_carlo) add("RMS θc Monte Carlo [rad]", fmt(rms.monte_carlo.value, 5) + " (95 %: " + (rms.monte_carlo.ci95 || []).map((v) => fmt(v, 5)).join("–") + ")");
      add("RMS θc linearization [rad]", fmt(rms.linearization, 5));
      if (rms.ratio) add("ratio MC / linearization", fmt(rms.ratio.value) + " (95 %: " + (rms.ratio.ci95 || []).map((v) => fmt(v)).join("–") + ")");
      add("realizations", String(r.realizations));
    }
    return rows;
  }

  // The result's convergence verdict as a warning (the CLI prints the same on stderr):
  // null when every number is shown to be converged, or when the kind has no numerics.
  function numericsWarning(r) {
    const n = r && r.numerics;
    if (!n || n.converged !== false) return null;
    const pct = (x) => (typeof x === "number" ? (100 * x).toFixed(2) + " %" : "not checked");
    if ("error_estimate" in n) {
      if (typeof n.error_estimate === "number")
        return "Not shown to be converged: error estimate " + pct(n.error_estimate) + " against " +
          ((n.check && n.check.reference) || "the check run") + " (tolerance " + pct(n.convergence_tol) + ").";
      if (n.check_error) return "Not shown to be converged: the check run failed (" + n.check_error + ").";
      return "Not checked for convergence (solver.verify is false).";
    }
    if ("not_converged" in n)
      return "Not shown to be converged: " + n.not_converged + " of " + n.points + " points (at " +
        (n.not_converged_speeds_mph || []).join(", ") + " mph); largest error estimate " + pct(n.max_error_estimate) + ".";
    if ("realizations_converged" in n)
      return "Not shown to be converged: " + n.realizations_converged + " of " + r.realizations +
        " realizations checked and converged; largest error estimate " + pct(n.max_error_estimate) + ".";
    return "Not shown to be converged.";
  }

  function paramsTable(kind, r) {
    if ((kind === "optimize" || kind === "stochastic_optimize") && r.best && r.best.params) {
      let base = r.baseline && r.baseline.params;
      if (!base && r.history && r.history.length) {
        base = {};
        for (const k of Object.keys(r.best.params)) base[k] = r.history[0][k];
      }
      const rows = Object.keys(r.best.params).map((k) => {
        const b = base ? base[k] : undefined, a = r.best.params[k];
        const ch = typeof b === "number" && b !== 0 ? fmt((100 * (a - b)) / b, 1) + " %" : "—";
        return [k, fmt(b, 1), fmt(a, 1), ch];
      });
      return el("div", {}, el("h3", { text: "Best parameters vs baseline" }), table(["parameter", "baseline", "best", "change"], rows));
    }
    if (kind === "sensitivity" && r.rows && r.rows.length) {
      return el("div", {}, el("h3", { text: "Sensitivity" }),
        table(["parameter", "value", "peak speed [mph]", "peak [deg]", "change [%]"],
          r.rows.map((x) => [x.parameter, String(x.value), fmt(x.peak_speed_mph, 1), fmt(x.peak_deg), fmt(x.change_pct, 1)]), 1));
    }
    if (kind === "sensitivity" && r.morris) {
      return el("div", {}, el("h3", { text: "Morris effects" }),
        table(["parameter", "μ", "μ*", "σ"], r.morris.effects.map((e) => [e.name, fmt(e.mu), fmt(e.mu_star), fmt(e.sigma)])));
    }
    return null;
  }

  let current = null; // id shown in the study view
  async function openStudy(id) {
    selected = id;
    current = id;
    for (const tr of document.querySelectorAll("#studies tbody tr")) tr.classList.toggle("selected", tr.getAttribute("data-id") === id);
    const view = $("study-view");
    view.hidden = false;
    view.setAttribute("data-study", id);
    const r = await api("/v1/studies/" + id);
    if (current !== id) return;
    if (!r.ok) { $("study-error").hidden = false; $("study-error").textContent = problemText(r.body); return; }
    renderStudy(r.body);
    if (r.body.status === "queued" || r.body.status === "running") {
      // Fallback poll (also drives headless runs, where timers advance virtual time).
      setTimeout(() => { if (current === id && !streams.has(id)) openStudy(id); }, 1000);
      setTimeout(() => { if (current === id && ["queued", "running"].includes($("study-view").getAttribute("data-state"))) openStudy(id); }, 1500);
      watch(id, (ev, d) => {
        if (current !== id) return;
        const p = d.progress || d;
        if (typeof p.done === "number") setProgress(p.done, p.total);
        if (ev === "state" && d.status) {
          setStatus(d.status);
          if (["succeeded", "failed", "cancelled"].includes(d.status)) { openStudy(id); refreshList(); }
        }
        if (ev === "deleted") { view.hidden = true; refreshList(); }
      });
    }
  }
  function setProgress(done, total) {
    $("study-progress").max = Math.max(1, total);
    $("study-progress").value = done;
    $("study-progress-text").textContent = done + "/" + total;
  }
  function setStatus(s) {
    const e = $("study-status");
    e.textContent = s;
    e.className = "status " + s;
    $("study-view").setAttribute("data-state", s);
  }

  async function renderStudy(s) {
    $("study-title").textContent = s.kind + " " + shortId(s.id);
    $("study-title").title = s.id;
    setStatus(s.status);
    setProgress(s.progress.done, s.progress.total);
    const err = $("study-error");
    err.hidden = !s.error;
    err.textContent = s.error || "";
    const dl = $("downloads"), kn = $("key-numbers"), pa = $("params"), plots = $("plots");
    dl.textContent = ""; kn.textContent = ""; pa.textContent = ""; plots.textContent = "";
    $("numerics-warning").hidden = true;
    if (s.status !== "succeeded") {
      document.body.setAttribute("data-state", s.status);
      return;
    }
    const base = "/v1/studies/" + s.id;
    dl.appendChild(el("strong", { text: "Download: " }));
    dl.appendChild(download(el("a", { text: "JSON" }), base + "/result", s.id + ".json"));
    dl.appendChild(download(el("a", { text: "CSV" }), base + "/result?format=csv", s.id + ".csv"));
    for (const p of s.plots || []) dl.appendChild(download(el("a", { text: p.name + ".svg" }), p.url, s.id + "-" + p.name + ".svg"));
    const figs = [];
    for (const p of s.plots || []) {
      const img = el("img", { alt: p.title, "data-plot": p.name, width: "900", height: "520" });
      figs.push(new Promise((res) => { img.addEventListener("load", res); img.addEventListener("error", res); }));
      plots.appendChild(el("figure", {}, img, el("figcaption", { text: p.title })));
      loadImage(img, p.url);
    }
    const r = await api(base + "/result");
    if (current !== s.id) return;
    if (r.ok) {
      const warn = numericsWarning(r.body);
      const w = $("numerics-warning");
      w.hidden = !warn;
      w.textContent = warn || "";
      const rows = keyNumbers(s.kind, r.body);
      if (rows.length) kn.appendChild(el("div", {}, el("h3", { text: "Key numbers" }), table(["quantity", "value"], rows)));
      const t = paramsTable(s.kind, r.body);
      if (t) pa.appendChild(t);
    } else {
      kn.textContent = problemText(r.body);
    }
    await Promise.all(figs);
    if (current === s.id) document.body.setAttribute("data-state", "succeeded");
  }

  // ------------------------------------------------------------ submit form
  let examples = [];
  async function loadExamples() {
    const r = await api("/v1/examples");
    if (!r.ok) { recordError("cannot load examples: " + r.status); return; }
    examples = r.body.items || [];
    const sel = $("example");
    sel.textContent = "";
    for (const ex of examples) sel.appendChild(el("option", { value: ex.name, text: ex.name }));
    sel.addEventListener("change", () => showExample(sel.value));
    if (examples.length) showExample(examples[0].name);
  }
  function showExample(name, edits) {
    const ex = examples.find((e) => e.name === name);
    if (!ex) return false;
    $("example").value = name;
    const spec = Object.assign({}, ex.spec, edits || {});
    $("spec").value = JSON.stringify(spec, null, 2);
    clearFormErrors();
    return true;
  }
  function clearFormErrors() {
    const ul = $("form-errors");
    ul.textContent = "";
    ul.hidden = true;
  }
  function showFormErrors(problem) {
    const ul = $("form-errors");
    ul.textContent = "";
    const errs = problem && problem.errors && problem.errors.length ? problem.errors : [{ field: "", message: problemText(problem) }];
    for (const e of errs) {
      ul.appendChild(el("li", { "data-field": e.field || "" }, e.field ? el("code", { text: e.field }) : null, (e.field ? ": " : "") + e.message));
    }
    ul.hidden = false;
    $("submit-form").setAttribute("data-state", "invalid");
  }
  async function submitSpec() {
    clearFormErrors();
    const text = $("spec").value;
    let spec;
    try { spec = JSON.parse(text); } catch (e) {
      showFormErrors({ errors: [{ field: "", message: "not valid JSON: " + e.message }] });
      return null;
    }
    $("submit-status").textContent = "submitting…";
    const r = await api("/v1/studies", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(spec) });
    if (!r.ok) {
      $("submit-status").textContent = "rejected (" + r.status + ")";
      showFormErrors(r.body);
      return null;
    }
    $("submit-form").setAttribute("data-state", "accepted");
    $("submit-status").textContent = "accepted: " + shortId(r.body.id);
    await refreshList();
    openStudy(r.body.id);
    return r.body.id;
  }

  // ------------------------------------------------------------ start
  async function start() {
    initToken();
    $("refresh").addEventListener("click", refreshList);
    $("filter-status").addEventListener("change", refreshList);
    $("filter-kind").addEventListener("change", refreshList);
    $("study-close").addEventListener("click", () => { $("study-view").hidden = true; current = null; selected = null; refreshList(); });
    $("submit-form").addEventListener("submit", (e) => { e.preventDefault(); submitSpec(); });
    await Promise.all([loadExamples(), refreshList()]);
    document.body.setAttribute("data-state", "ready");
    // ?submit=<example>[&edit=<json object merged into the spec>] submits at once;
    // ?study=<id> opens a study.
    const q = new URLSearchParams(location.search);
    if (q.get("submit")) {
      let edits = {};
      if (q.get("edit")) {
        try { edits = JSON.parse(q.get("edit")); } catch (e) { recordError("bad edit parameter: " + e.message); }
      }
      if (!showExample(q.get("submit"), edits)) { recordError("no example named " + q.get("submit")); return; }
      if (q.get("raw")) $("spec").value = q.get("raw");
      document.body.setAttribute("data-state", "submitting");
      const id = await submitSpec();
      if (!id) document.body.setAttribute("data-state", "invalid");
    } else if (q.get("study")) {
      openStudy(q.get("study"));
    }
  }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start);
  else start();
})();
