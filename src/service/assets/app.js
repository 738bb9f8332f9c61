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
      startLive();
    });
    $("token-clear").addEventListener("click", () => {
      sessionStorage.removeItem(TOKEN_KEY);
      $("token").value = "";
      refreshList();
      startLive();
    });
  }

  // ------------------------------------------------------------ one event stream for all studies
  // GET /v1/events carries the state and progress of every study (new ones too) on one
  // connection: a stream per row would exhaust the browser's six connections per host
  // and block every other request. Read with fetch (EventSource cannot send an
  // Authorization header); reconnects when the server ends it.
  const listeners = new Set(); // fn(event, data)
  let liveCtl = null;
  let liveGeneration = 0;
  function startLive() {
    if (liveCtl) liveCtl.abort();
    const ctl = new AbortController();
    liveCtl = ctl;
    const gen = ++liveGeneration;
    (async () => {
      try {
        const r = await fetch("/v1/events", { headers: authHeaders({ Accept: "text/event-stream" }), signal: ctl.signal });
        if (!r.ok || !r.body) { if (r.status !== 401) setTimeout(() => { if (gen === liveGeneration) startLive(); }, 3000); return; }
        document.body.setAttribute("data-live", "open");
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
            if (!data) continue;
            let parsed = data;
            try { parsed = JSON.parse(data); } catch (_) { /* plain text */ }
            for (const f of listeners) f(ev, parsed);
          }
        }
        if (gen === liveGeneration) setTimeout(() => { if (gen === liveGeneration) startLive(); }, 500);
      } catch (e) {
        if (e.name !== "AbortError") { console.warn("event stream", e); if (gen === liveGeneration) setTimeout(() => { if (gen === liveGeneration) startLive(); }, 3000); }
      }
    })();
  }

  // ------------------------------------------------------------ list
  const PAGE = 50;
  let nextCursor = null;
  const rows = new Map(); // id -> {tr, prog, progText, status, live}
  const picked = new Set(); // ids checked for compare
  function filters() {
    return { status: $("filter-status").value, kind: $("filter-kind").value, name: $("filter-name").value.trim(), tag: $("filter-tag").value.trim() };
  }
  function matchesFilters(s) {
    const f = filters();
    if (f.status && s.status !== f.status) return false;
    if (f.kind && s.kind !== f.kind) return false;
    if (f.name && !(s.name || "").toLowerCase().includes(f.name.toLowerCase())) return false;
    if (f.tag && !(s.tags || []).includes(f.tag)) return false;
    return true;
  }
  function fmtTime(t) { return (t || "").replace("T", " ").replace(/\.\d+/, "").replace("Z", ""); }
  function setRowState(row, d) {
    const p = d.progress || d;
    if (typeof p.done === "number") {
      row.prog.max = Math.max(1, p.total); row.prog.value = p.done;
      row.progText.textContent = " " + p.done + "/" + p.total;
    }
    if (d.status) { row.status.textContent = d.status; row.status.className = "status " + d.status; row.tr.setAttribute("data-status", d.status); }
  }
  function nameCell(s) {
    const td = el("td", { class: "name" });
    if (s.name) td.appendChild(el("span", { text: s.name }));
    for (const t of s.tags || []) td.appendChild(el("span", { class: "tag", text: t }));
    return td;
  }
  function makeRow(s) {
    const prog = el("progress", { max: String(Math.max(1, s.progress.total)), value: String(s.progress.done) });
    const progText = el("span", { class: "muted", text: " " + s.progress.done + "/" + s.progress.total });
    const status = el("span", { class: "status " + s.status, text: s.status });
    const box = el("input", { type: "checkbox", "aria-label": "select for compare", onclick: (e) => e.stopPropagation(),
      onchange: (e) => { if (e.target.checked) picked.add(s.id); else picked.delete(s.id); $("compare-btn").disabled = picked.size < 2; } });
    box.checked = picked.has(s.id);
    const tr = el("tr", { "data-id": s.id, "data-status": s.status, class: s.id === current ? "selected" : null, onclick: () => go("#/studies/" + s.id) },
      el("td", {}, box),
      el("td", {}, el("a", { href: "#/studies/" + s.id, onclick: (e) => e.preventDefault() }, el("code", { text: shortId(s.id), title: s.id }))),
      nameCell(s),
      el("td", { text: s.kind }),
      el("td", {}, status),
      el("td", {}, prog, progText),
      el("td", { text: fmtTime(s.created_at) }));
    const row = { tr, prog, progText, status, live: 0, study: s };
    rows.set(s.id, row);
    return row;
  }
  let listSeq = 0;
  async function loadList(reset) {
    const seq = ++listSeq;
    const q = new URLSearchParams({ limit: String(PAGE) });
    const f = filters();
    for (const k of ["status", "kind", "name", "tag"]) if (f[k]) q.set(k, f[k]);
    if (!reset && nextCursor) q.set("cursor", nextCursor);
    const r = await api("/v1/studies?" + q);
    if (seq !== listSeq) return;
    const tbody = $("studies").querySelector("tbody");
    if (reset) { tbody.textContent = ""; rows.clear(); }
    if (!r.ok) {
      $("list-empty").hidden = false;
      $("list-empty").textContent = r.status === 401 ? "Unauthorized: paste the service's bearer token above." : problemText(r.body);
      $("list-more").hidden = true;
      return;
    }
    const items = r.body.items || [];
    for (const s of items) if (!rows.has(s.id)) tbody.appendChild(makeRow(s).tr);
    nextCursor = r.body.next_cursor || null;
    $("list-more").hidden = !nextCursor;
    $("list-empty").hidden = rows.size > 0;
    $("list-empty").textContent = "No studies match.";
    document.body.setAttribute("data-list-rows", String(rows.size));
  }
  const refreshList = () => loadList(true);
  // A study the list has not seen (submitted elsewhere): shown on top if it matches.
  const fetching = new Set();
  async function addNew(id) {
    if (rows.has(id) || fetching.has(id)) return;
    fetching.add(id);
    try {
      const r = await api("/v1/studies/" + id);
      if (!r.ok || rows.has(id) || !matchesFilters(r.body)) return;
      const tbody = $("studies").querySelector("tbody");
      const first = tbody.firstChild && rows.get(tbody.firstChild.getAttribute("data-id"));
      // Older than the newest row shown: it belongs on a later page, not on top.
      if (first && (first.study.created_at || "") > (r.body.created_at || "")) return;
      const row = makeRow(r.body);
      row.tr.classList.add("new");
      tbody.insertBefore(row.tr, tbody.firstChild);
      $("list-empty").hidden = true;
      document.body.setAttribute("data-list-rows", String(rows.size));
    } finally { fetching.delete(id); }
  }
  listeners.add((ev, d) => {
    const id = d && d.id;
    if (!id) return;
    const row = rows.get(id);
    if (ev === "deleted") { if (row) { row.tr.remove(); rows.delete(id); } return; }
    if (ev !== "state" && ev !== "progress") return;
    if (!row) { addNew(id); return; }
    row.tr.setAttribute("data-live-events", String(++row.live));
    setRowState(row, d);
  });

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

  // An optimum on a bound of its design space is a hint to widen the bounds (or that
  // the design variable wants a value the bounds forbid).
  function boundsWarning(spec, r) {
    const design = spec && spec.design, best = r && r.best && r.best.params;
    if (!design || !best) return null;
    const hits = [];
    for (const [k, b] of Object.entries(design)) {
      const v = best[k];
      if (!Array.isArray(b) || b.length !== 2 || typeof v !== "number") continue;
      const tol = 1e-6 * Math.abs(b[1] - b[0]);
      if (Math.abs(v - b[0]) <= tol) hits.push(k + " at its lower bound " + b[0]);
      else if (Math.abs(v - b[1]) <= tol) hits.push(k + " at its upper bound " + b[1]);
    }
    return hits.length ? "Optimum on the bounds of the design space: " + hits.join(", ") + "; widen the bounds to see whether it moves." : null;
  }

  let current = null; // id shown in the study view
  let currentStudy = null;
  let openedAt = 0;
  async function openStudy(id) {
    if (current !== id) openedAt = performance.now();
    current = id;
    const view = $("study-view");
    $("compare-view").hidden = true;
    view.hidden = false;
    view.setAttribute("data-study", id);
    const r = await api("/v1/studies/" + encodeURIComponent(id));
    if (current !== id) return;
    if (!r.ok) {
      $("study-title").textContent = "Study " + id;
      $("study-error").hidden = false; $("study-error").textContent = problemText(r.body);
      document.body.setAttribute("data-state", "not-found");
      return;
    }
    if (r.body.id !== id) {
      // A prefix: show the full id in the URL.
      current = r.body.id;
      view.setAttribute("data-study", r.body.id);
      history.replaceState(null, "", "#/studies/" + r.body.id);
      noteUrl();
    }
    for (const tr of document.querySelectorAll("#studies tbody tr")) tr.classList.toggle("selected", tr.getAttribute("data-id") === current);
    await renderStudy(r.body);
    if (r.body.status === "queued" || r.body.status === "running") pollStudy(r.body.id);
  }
  // Backstop of the stream (and what drives headless runs, whose timers advance virtual
  // time): re-read an active study now and then; re-render only when its status moved.
  let pollTok = 0;
  function pollStudy(id) {
    const tok = ++pollTok;
    setTimeout(async () => {
      if (current !== id || tok !== pollTok) return;
      const r = await api("/v1/studies/" + id);
      if (current !== id || !r.ok) return;
      if (r.body.status !== $("study-view").getAttribute("data-state")) { openStudy(id); return; }
      setProgress(r.body.progress.done, r.body.progress.total);
      setBest(r.body.progress.best);
      pollStudy(id);
    }, 1500);
  }
  function closeStudy() { $("study-view").hidden = true; current = null; currentStudy = null; }
  // The study view follows its study on the shared stream.
  listeners.add((ev, d) => {
    if (!current || !d || d.id !== current) return;
    if (ev === "deleted") { go("#/"); return; }
    const p = d.progress || d;
    if (typeof p.done === "number") setProgress(p.done, p.total);
    if ("best" in p) setBest(p.best);
    if (ev === "state" && d.status) {
      const was = $("study-view").getAttribute("data-state");
      setStatus(d.status);
      if (d.status !== was && ["succeeded", "failed", "cancelled"].includes(d.status)) openStudy(current);
    }
  });
  // ETA of a running study from the progress rate seen in this page (no clock skew).
  let rate = null; // {id, t0, d0}
  function setProgress(done, total) {
    $("study-progress").max = Math.max(1, total);
    $("study-progress").value = done;
    let text = done + "/" + total;
    const st = $("study-view").getAttribute("data-state");
    if (current && (st === "running" || st === "queued") && done < total) {
      const now = performance.now();
      if (!rate || rate.id !== current || done < rate.d0) rate = { id: current, t0: now, d0: done };
      const dt = (now - rate.t0) / 1000, dd = done - rate.d0;
      if (dd > 0 && dt > 0.5) {
        const eta = ((total - done) * dt) / dd;
        text += ", ETA ~" + (eta < 90 ? Math.round(eta) + " s" : Math.round(eta / 60) + " min");
      }
    }
    $("study-progress-text").textContent = text;
  }
  // A running optimization's best design so far (progress.best), while it runs.
  function setBest(b) {
    const e = $("study-best");
    const st = $("study-view").getAttribute("data-state");
    if (!b || typeof b.best_objective !== "number" || st !== "running") { e.hidden = true; e.textContent = ""; return; }
    const design = Object.entries(b.best_design || {})
      .map(([k, v]) => k + " = " + (Math.abs(v) >= 100 ? Math.round(v) : Number(v.toPrecision(4))))
      .join(", ");
    // The objective in its unit (optimize's `objective`; the seed's E is in rad).
    const measure = (currentStudy && currentStudy.spec && currentStudy.spec.objective) || "max_abs_rock_angle";
    const f = b.best_objective, p4 = (v) => Number(v.toPrecision(4));
    const value = {
      max_abs_rock_angle: "max |θc| " + p4(f) + " rad (" + p4((f * 180) / Math.PI) + "°)",
      peak_to_peak_rock_angle: "θc peak to peak " + p4(f) + "°",
      min_wheel_load: "min wheel load " + p4(-100 * f) + " % of static",
      max_side_bearing_force: "max side-bearing force " + p4(f) + " lbf",
      fleet_exceedance: "fleet P(exceed) " + p4(100 * f) + " %",
    }[measure] || p4(f);
    e.textContent = "best so far: " + value + " after " + b.evaluations + " evaluations" +
      (design ? " (" + design + ")" : "");
    e.setAttribute("data-best", String(b.best_objective));
    e.hidden = false;
  }
  function setStatus(s) {
    const e = $("study-status");
    e.textContent = s;
    e.className = "status " + s;
    $("study-view").setAttribute("data-state", s);
    $("act-cancel").hidden = !(s === "queued" || s === "running");
  }
  // `{name or kind}-{short id}.{ext}`, as the server names its downloads.
  function fileName(s, ext) {
    const base = ((s.name || "").trim() || s.kind).replace(/[^A-Za-z0-9._-]/g, "_").slice(0, 60);
    return base + "-" + shortId(s.id) + "." + ext;
  }
  function showLabels(s) {
    const p = $("study-labels");
    p.textContent = "";
    if (s.name) p.appendChild(el("strong", { class: "name", text: s.name + " " }));
    for (const t of s.tags || []) p.appendChild(el("span", { class: "tag", text: t }));
    if (s.notes) p.appendChild(el("span", { class: "notes", text: s.notes }));
    p.hidden = !(s.name || (s.tags || []).length || s.notes);
  }

  async function renderStudy(s) {
    currentStudy = s;
    $("study-title").textContent = (s.name ? s.name + " — " : "") + s.kind + " " + shortId(s.id);
    $("study-title").title = s.id;
    showLabels(s);
    $("labels-form").hidden = true;
    const spec = $("study-spec");
    spec.textContent = JSON.stringify(s.spec, null, 2);
    spec.hidden = true;
    $("act-spec").textContent = "Show spec";
    setStatus(s.status);
    setProgress(s.progress.done, s.progress.total);
    setBest(s.progress.best);
    const err = $("study-error");
    err.hidden = !s.error;
    err.textContent = s.error || "";
    const dl = $("downloads"), kn = $("key-numbers"), pa = $("params"), plots = $("plots");
    dl.textContent = ""; kn.textContent = ""; pa.textContent = ""; plots.textContent = "";
    $("numerics-warning").hidden = true;
    const base = "/v1/studies/" + s.id;
    dl.appendChild(el("strong", { text: "Download: " }));
    dl.appendChild(download(el("a", { text: "report (HTML)", "data-download": "report" }), base + "/report", fileName(s, "report.html")));
    if (s.status !== "succeeded") {
      document.body.setAttribute("data-state", s.status);
      $("study-view").scrollIntoView({ block: "start" });
      return;
    }
    const d = s.downloads || { json: true, csv: false };
    if (d.json) dl.appendChild(download(el("a", { text: "JSON", "data-download": "json" }), base + "/result", fileName(s, "json")));
    if (d.csv) dl.appendChild(download(el("a", { text: "CSV", "data-download": "csv" }), base + "/result?format=csv", fileName(s, "csv")));
    for (const p of s.plots || []) dl.appendChild(download(el("a", { text: p.name + ".svg" }), p.url, fileName(s, p.name + ".svg")));
    const figs = [];
    for (const p of s.plots || []) {
      const img = el("img", { alt: p.title, "data-plot": p.name, width: "900", height: "520", title: "click to enlarge" });
      img.addEventListener("click", () => { if (img.src) window.open(img.src, "_blank", "noopener"); });
      figs.push(new Promise((res) => { img.addEventListener("load", res); img.addEventListener("error", res); }));
      plots.appendChild(el("figure", {}, img, el("figcaption", { text: p.title })));
      loadImage(img, p.url);
    }
    $("study-view").scrollIntoView({ block: "start" });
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
      // The result's own warnings (optimum on a bound, presets included; a linearization
      // outside its range); older results without them fall back to the spec's bounds.
      const warns = Array.isArray(r.body.warnings) ? r.body.warnings : [];
      const onBounds = warns.length ? null : boundsWarning(s.spec, r.body);
      if (onBounds) warns.push(onBounds);
      warns.forEach((w, i) => pa.appendChild(el("p", { id: i === 0 ? "bounds-warning" : null, class: "warning result-warning", role: "alert", text: w })));
    } else {
      kn.textContent = problemText(r.body);
    }
    await Promise.all(figs);
    if (current === s.id) {
      $("study-view").setAttribute("data-open-ms", String(Math.round(performance.now() - openedAt)));
      document.body.setAttribute("data-state", "succeeded");
    }
  }

  // ------------------------------------------------------------ study actions
  function initActions() {
    $("act-cancel").addEventListener("click", async () => {
      if (!current) return;
      const r = await api("/v1/studies/" + current + "/cancel", { method: "POST" });
      if (!r.ok) recordError("cancel: " + problemText(r.body));
    });
    $("act-delete").addEventListener("click", async () => {
      if (!current || !currentStudy) return;
      if (!window.confirm("Delete study " + (currentStudy.name || currentStudy.kind) + " " + shortId(current) + " and its result? This cannot be undone.")) return;
      const id = current;
      const r = await api("/v1/studies/" + id, { method: "DELETE" });
      if (!r.ok && r.status !== 404) { recordError("delete: " + problemText(r.body)); return; }
      const row = rows.get(id);
      if (row) { row.tr.remove(); rows.delete(id); }
      picked.delete(id);
      go("#/");
    });
    $("act-spec").addEventListener("click", () => {
      const p = $("study-spec");
      p.hidden = !p.hidden;
      $("act-spec").textContent = p.hidden ? "Show spec" : "Hide spec";
    });
    $("act-resubmit").addEventListener("click", () => {
      if (!currentStudy) return;
      const spec = Object.assign({}, currentStudy.spec);
      if ((currentStudy.tags || []).length) spec.tags = currentStudy.tags;
      if (currentStudy.notes) spec.notes = currentStudy.notes;
      $("spec").value = JSON.stringify(spec, null, 2);
      $("submit-name").value = currentStudy.name || "";
      clearFormErrors();
      $("submit-status").textContent = "edit the spec of " + shortId(currentStudy.id) + " and submit";
      $("submit-view").scrollIntoView({ block: "start" });
      $("spec").focus();
    });
    $("act-labels").addEventListener("click", () => {
      if (!currentStudy) return;
      $("lab-name").value = currentStudy.name || "";
      $("lab-tags").value = (currentStudy.tags || []).join(", ");
      $("lab-notes").value = currentStudy.notes || "";
      $("labels-errors").hidden = true;
      $("labels-form").hidden = false;
    });
    $("lab-cancel").addEventListener("click", () => { $("labels-form").hidden = true; });
    $("labels-form").addEventListener("submit", async (e) => {
      e.preventDefault();
      if (!current) return;
      const tags = $("lab-tags").value.split(",").map((t) => t.trim()).filter((t) => t);
      const body = { name: $("lab-name").value.trim() || null, tags, notes: $("lab-notes").value.trim() || null };
      const r = await api("/v1/studies/" + current, { method: "PATCH", headers: { "Content-Type": "application/merge-patch+json" }, body: JSON.stringify(body) });
      const ul = $("labels-errors");
      ul.textContent = "";
      if (!r.ok) {
        for (const x of (r.body && r.body.errors) || [{ field: "", message: problemText(r.body) }])
          ul.appendChild(el("li", { "data-field": x.field || "" }, x.field ? el("code", { text: x.field }) : null, (x.field ? ": " : "") + x.message));
        ul.hidden = false;
        return;
      }
      currentStudy = Object.assign(currentStudy, { name: r.body.name, tags: r.body.tags, notes: r.body.notes });
      showLabels(currentStudy);
      $("study-title").textContent = (r.body.name ? r.body.name + " — " : "") + r.body.kind + " " + shortId(r.body.id);
      $("labels-form").hidden = true;
      const row = rows.get(current);
      if (row) { const td = nameCell(r.body); row.tr.replaceChild(td, row.tr.children[2]); row.study = Object.assign(row.study, r.body); }
    });
  }

  // ------------------------------------------------------------ compare view
  let comparing = null;
  function verdictEl(v, yes, no) {
    const cls = v.ok === true ? "pass" : v.ok === false ? "fail" : "unknown";
    return el("span", {}, el("span", { class: "verdict " + cls, text: v.ok === true ? yes : v.ok === false ? no : "unknown" }), " ", el("span", { class: "muted", text: v.detail || "" }));
  }
  function cellText(v) {
    if (typeof v === "number") return Number.isInteger(v) ? String(v) : fmt(v, 4);
    if (Array.isArray(v)) return v.map(cellText).join(" – ");
    if (v === null || v === undefined) return "—";
    return typeof v === "object" ? JSON.stringify(v) : String(v);
  }
  async function openCompare(ids) {
    const key = ids.join(",");
    comparing = key;
    closeStudy();
    const view = $("compare-view");
    view.hidden = false;
    $("compare-ids").textContent = ids.map((i) => i.slice(0, 8)).join(" vs ");
    for (const id of ["compare-summary", "compare-differences", "compare-plots", "compare-downloads"]) $(id).textContent = "";
    $("compare-error").hidden = true;
    view.scrollIntoView({ block: "start" });
    const r = await api("/v1/compare?ids=" + encodeURIComponent(key));
    if (comparing !== key) return;
    if (!r.ok) {
      $("compare-error").hidden = false;
      $("compare-error").textContent = problemText(r.body);
      document.body.setAttribute("data-state", "compare-failed");
      return;
    }
    const c = r.body;
    const label = (s) => (s.name ? s.name : s.kind) + " " + shortId(s.id);
    const head = ["quantity"].concat(c.studies.map(label));
    const lines = [
      ["kind"].concat(c.studies.map((s) => s.kind)),
      ["status"].concat(c.studies.map((s) => s.status)),
    ];
    const labels = [];
    for (const s of c.studies) for (const k of s.key_numbers) if (!labels.includes(k.label)) labels.push(k.label);
    for (const l of labels) lines.push([l].concat(c.studies.map((s) => { const k = s.key_numbers.find((x) => x.label === l); return k ? cellText(k.value) : "—"; })));
    const t = table(head, lines);
    const tb = t.querySelector("tbody");
    for (const [what, yes, no] of [["criteria", "pass", "FAIL"], ["numerics", "converged", "NOT converged"]]) {
      tb.appendChild(el("tr", { "data-verdict": what }, el("td", { text: what }), ...c.studies.map((s) => el("td", {}, verdictEl(s[what], yes, no)))));
    }
    $("compare-summary").appendChild(el("div", {}, el("h3", { text: "Key numbers and verdicts" }), t));
    const diffs = c.differences.map((d) => [d.path].concat(d.values.map(cellText)));
    const dt = diffs.length ? table(["parameter"].concat(c.studies.map(label)), diffs) : el("p", { class: "muted", text: "The effective specs are the same." });
    dt.id = "differences";
    $("compare-differences").appendChild(el("div", {}, el("h3", { text: "Parameter differences (" + diffs.length + ")" }), dt));
    const dl = $("compare-downloads");
    dl.appendChild(download(el("a", { text: "report (HTML)", "data-download": "compare-report" }), c.links.report, "compare-" + c.ids.map(shortId).join("-") + "-report.html"));
    const figs = [];
    for (const p of c.plots) {
      const img = el("img", { alt: p.title, "data-plot": "compare-" + p.name, width: "900", height: "520" });
      figs.push(new Promise((res) => { img.addEventListener("load", res); img.addEventListener("error", res); }));
      $("compare-plots").appendChild(el("figure", {}, img, el("figcaption", { text: p.title })));
      loadImage(img, p.url);
    }
    await Promise.all(figs);
    if (comparing === key) document.body.setAttribute("data-state", "compared");
  }
  function closeCompare() { $("compare-view").hidden = true; comparing = null; }

  // ------------------------------------------------------------ routes
  // #/studies/{id}, #/compare?ids=A,B; back and forward work (hashchange).
  function noteUrl() { document.body.setAttribute("data-url", location.href); }
  function go(hash) {
    if (location.hash === hash) route(); else location.hash = hash;
  }
  function route() {
    noteUrl();
    const h = location.hash.replace(/^#/, "");
    let m;
    if ((m = h.match(/^\/studies\/([0-9A-Za-z-]+)$/))) {
      closeCompare();
      openStudy(m[1]);
    } else if ((m = h.match(/^\/compare\?(.*)$/))) {
      const ids = (new URLSearchParams(m[1]).get("ids") || "").split(",").map((x) => x.trim()).filter((x) => x);
      openCompare(ids);
    } else {
      closeStudy();
      closeCompare();
      for (const tr of document.querySelectorAll("#studies tbody tr.selected")) tr.classList.remove("selected");
      if (applyListQuery()) refreshList();
    }
  }
  // #/?status=&kind=&name=&tag= : the list's filters (a link to a filtered list).
  const FILTERS = ["status", "kind", "name", "tag"];
  function applyListQuery() {
    const m = location.hash.match(/^#\/\?(.*)$/);
    const q = new URLSearchParams(m ? m[1] : "");
    let changed = false;
    for (const k of FILTERS) {
      const v = q.get(k) || "";
      if ($("filter-" + k).value !== v) { $("filter-" + k).value = v; changed = true; }
    }
    return changed;
  }
  function filtersChanged() {
    if (!current && !comparing) {
      const q = new URLSearchParams();
      const f = filters();
      for (const k of FILTERS) if (f[k]) q.set(k, f[k]);
      const qs = q.toString();
      history.replaceState(null, "", location.pathname + location.search + (qs ? "#/?" + qs : "#/"));
      noteUrl();
    }
    refreshList();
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
    // Nothing of an earlier attempt (e.g. "rejected (422)") stays beside the new outcome.
    clearFormErrors();
    $("submit-status").textContent = "";
    $("submit-form").removeAttribute("data-state");
    const text = $("spec").value;
    let spec;
    try { spec = JSON.parse(text); } catch (e) {
      $("submit-status").textContent = "not sent";
      showFormErrors({ errors: [{ field: "", message: "not valid JSON: " + e.message }] });
      return null;
    }
    const name = $("submit-name").value.trim();
    if (name && spec && typeof spec === "object" && !Array.isArray(spec) && !("name" in spec)) spec.name = name;
    $("submit-status").textContent = "submitting…";
    const r = await api("/v1/studies", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(spec) });
    if (!r.ok) {
      $("submit-status").textContent = "rejected (" + r.status + ")";
      showFormErrors(r.body);
      return null;
    }
    $("submit-form").setAttribute("data-state", "accepted");
    $("submit-status").textContent = "accepted: " + shortId(r.body.id);
    addNew(r.body.id);
    go("#/studies/" + r.body.id);
    return r.body.id;
  }

  // ------------------------------------------------------------ start
  async function start() {
    initToken();
    initActions();
    $("refresh").addEventListener("click", refreshList);
    $("list-more").addEventListener("click", () => loadList(false));
    for (const id of ["filter-status", "filter-kind"]) $(id).addEventListener("change", filtersChanged);
    let typing = null;
    for (const id of ["filter-name", "filter-tag"]) $(id).addEventListener("input", () => { clearTimeout(typing); typing = setTimeout(filtersChanged, 300); });
    applyListQuery();
    $("compare-btn").addEventListener("click", () => { if (picked.size >= 2) go("#/compare?ids=" + Array.from(picked).join(",")); });
    $("study-close").addEventListener("click", () => go("#/"));
    $("compare-close").addEventListener("click", () => go("#/"));
    $("submit-form").addEventListener("submit", (e) => { e.preventDefault(); submitSpec(); });
    window.addEventListener("hashchange", route);
    await Promise.all([loadExamples(), refreshList()]);
    // After the first page: the stream starts by telling every active study's state.
    startLive();
    document.body.setAttribute("data-state", "ready");
    // ?submit=<example>[&edit=<json object merged into the spec>][&raw=<spec text>]
    // [&then=<spec text submitted next>] submits at once, then replaces the URL with the
    // study's own (#/studies/{id}), so a reload shows the study and submits nothing;
    // ?study=<id> is the old form of #/studies/{id}.
    const q = new URLSearchParams(location.search);
    if (q.get("submit")) {
      let edits = {};
      if (q.get("edit")) {
        try { edits = JSON.parse(q.get("edit")); } catch (e) { recordError("bad edit parameter: " + e.message); }
      }
      // Whatever happens next, a reload must not submit again.
      history.replaceState(null, "", location.pathname + location.hash);
      noteUrl();
      if (!showExample(q.get("submit"), edits)) { recordError("no example named " + q.get("submit")); return; }
      if (q.get("raw")) $("spec").value = q.get("raw");
      document.body.setAttribute("data-state", "submitting");
      const id = await submitSpec();
      if (!id) document.body.setAttribute("data-state", "invalid");
      if (q.get("then") !== null) {
        $("spec").value = q.get("then");
        const again = await submitSpec();
        document.body.setAttribute("data-state", again ? "submitted-again" : "invalid-again");
      }
      return;
    }
    if (q.get("study")) {
      history.replaceState(null, "", location.pathname + "#/studies/" + q.get("study"));
    }
    route();
  }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start);
  else start();
})();
