// The dashboard page: polls /api/state once a second and redraws what changed.
"use strict";

const POLL_MS = 1000;
let version = null;
let figuresVersion = null;

function $(id) { return document.getElementById(id); }

function pct(v) { return v === null || v === undefined ? "–" : (100 * v).toFixed(1) + "%"; }
function num(v, digits) { return v === null || v === undefined ? "–" : Number(v).toFixed(digits); }

function setValue(id, text, value) {
  const el = $(id);
  el.textContent = text;
  el.dataset.value = value === null || value === undefined ? "" : String(value);
}

function named(names, units, values) {
  return values.map((v, i) => `${names[i] || "x" + i} ${num(v, 3)}${units[i] ? " " + units[i] : ""}`).join(", ");
}

function showTiles(st) {
  const run = st.run;
  $("title").textContent = `bothrow · run ${run.id}`;
  $("run-line").textContent = `${run.preset || "?"} on ${run.cell || "?"}, started ${(run.started || "").replace("T", " ").replace("+00:00", "")} UTC`;
  $("store").textContent = st.store;
  $("window").textContent = st.window;
  $("split-window").textContent = st.window;
  const rec = st.success_recent;
  setValue("success-recent", pct(rec.rate), rec.rate);
  $("success-recent-n").textContent = rec.n ? `${rec.successes} of ${rec.n} known outcomes` : "no known outcome yet";
  if (st.esr) {
    setValue("esr", pct(st.esr.value), st.esr.value);
    const band = st.esr.lower === null ? "no band (the model has none)"
      : `5-95% band ${pct(st.esr.lower)} – ${pct(st.esr.upper)}`;
    $("esr-band").textContent = `${band}; model on ${st.esr.n} throws (to #${st.esr.seq})`;
  } else {
    setValue("esr", "–", null);
    $("esr-band").textContent = st.mapper.error ? `no map: ${st.mapper.error}` : "waiting for a model";
  }
  setValue("throws", String(st.throws), st.throws);
  $("success-all").textContent = st.success_all === null ? "" : `success overall ${pct(st.success_all)}`;
  setValue("misses", String(st.misses), st.misses);
  $("unknown").textContent = `${st.unknown} unknown (camera could not tell)`;
  const rate = st.throw_rate_per_min;
  setValue("rate", rate === null ? "–" : `${num(rate, rate >= 100 ? 0 : 1)}/min`, rate);
  $("last-throw").textContent = st.last_throw_age_s === null ? "no throw yet"
    : `last throw #${st.last_seq}, ${num(st.last_throw_age_s, 0)} s ago`;
  const c = st.cycle;
  setValue("cycle", c.mean_ms === null ? "–" : `${num(c.mean_ms, 0)} ms`, c.mean_ms);
  const spm = $("cycle-sub");
  spm.dataset.value = c.sorted_per_min === null ? "" : String(c.sorted_per_min);
  spm.dataset.recent = c.sorted_per_min_recent === null ? "" : String(c.sorted_per_min_recent);
  spm.textContent = c.mean_ms === null ? "– sorted/min: the log has no cycle times" :
    `${num(c.sorted_per_min, 1)} sorted/min (misses as lost time), last ${c.window}: ` +
    `${num(c.sorted_per_min_recent, 1)}/min; over ${c.known} timed throws`;
  const r = st.refit;
  setValue("refit-n", r.model_n === null || r.model_n === undefined ? "–" : `n = ${r.model_n}`, r.model_n);
  $("refit").textContent = r.model_n === null || r.model_n === undefined ? "no model yet" :
    `deciding model on ${r.model_n} throws, backlog ${r.backlog ?? "–"}, last fit ` +
    `${r.refit_s === null ? "–" : num(r.refit_s, 2) + " s"}; waited for a refit ${r.waits} of ${r.window} throws`;
  for (const td of document.querySelectorAll("#split td[data-phase]")) {
    const v = st.time_split_ms[td.dataset.phase];
    td.textContent = v === null ? "–" : num(v, v < 1 ? 3 : 1);
    td.dataset.value = v === null ? "" : String(v);
  }
  const status = $("status");
  const age = st.last_throw_age_s;
  if (age !== null && age < 30) { status.textContent = "live"; status.className = "status live"; }
  else { status.textContent = age === null ? "no throws yet" : "no new throw for " + num(age, 0) + " s"; status.className = "status idle"; }
}

function showMapNote(st) {
  const m = st.map;
  const el = $("unsure");
  if (!m) { el.textContent = ""; el.dataset.regions = "[]"; return; }
  el.dataset.regions = JSON.stringify(m.unsure);
  if (m.band_width === null) { el.textContent = `(${m.model} has no credible band)`; return; }
  const cm = (s) => (100 * s).toFixed(1);
  if (!m.unsure.length) {
    el.textContent = `— sure everywhere: band no wider than ${m.unsure_width} at any position`;
    return;
  }
  const where = m.unsure.map(([a, b]) => a === b ? `${cm(a)} cm` : `${cm(a)} to ${cm(b)} cm`).join(", ");
  el.textContent = `— throws would teach the controller most at ${where} (unsure: band wider ` +
    `than ${m.unsure_width}; widest ${num(m.most_unsure.width, 2)} at ${cm(m.most_unsure.s)} cm)`;
}

function showDrift(st) {
  const el = $("drift");
  el.replaceChildren();
  if (!st.drift.length) { el.textContent = "none recorded"; el.dataset.count = "0"; return; }
  el.dataset.count = String(st.drift.length);
  const ul = document.createElement("ul");
  for (const d of st.drift.slice(-10).reverse()) {
    const li = document.createElement("li");
    li.textContent = Object.entries(d).filter(([k]) => k !== "run_id")
      .map(([k, v]) => `${k}: ${typeof v === "object" ? JSON.stringify(v) : v}`).join(", ");
    ul.appendChild(li);
  }
  el.appendChild(ul);
}

function cell(tr, text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  tr.appendChild(td);
  return td;
}

function showThrows(st) {
  const body = document.querySelector("#last-throws tbody");
  body.replaceChildren();
  const run = st.run;
  for (const t of st.last_throws) {
    const tr = document.createElement("tr");
    tr.dataset.seq = String(t.seq);
    cell(tr, String(t.seq));
    cell(tr, (t.finished_at || "").replace("T", " ").replace("+00:00", ""));
    cell(tr, named(run.context_names, run.context_units, t.context));
    cell(tr, named(run.action_names, run.action_units, t.action));
    cell(tr, t.reason ? `${t.outcome} (${t.reason})` : t.outcome, t.outcome);
    cell(tr, t.p_success === null ? "–" : num(t.p_success, 2) +
      (t.p_lower === null ? "" : ` [${num(t.p_lower, 2)}, ${num(t.p_upper, 2)}]`));
    cell(tr, t.decision_ms === null ? "–" : num(t.decision_ms, 3));
    const ev = cell(tr, t.evidence ? "" : "–");
    if (t.evidence) {
      const a = document.createElement("a");
      a.href = `/evidence/${t.seq}.png`;
      const img = document.createElement("img");
      img.className = "evidence";
      img.alt = `camera evidence of throw ${t.seq}`;
      img.src = a.href;
      a.appendChild(img);
      ev.appendChild(a);
    }
    body.appendChild(tr);
  }
}

function refreshFigures(v) {
  for (const name of ["learning", "map", "split"]) {
    $("fig-" + name).src = `/fig/${name}.svg?v=${encodeURIComponent(v)}`;
  }
}

async function tick() {
  try {
    const r = await fetch("/api/state", { cache: "no-store", credentials: "same-origin" });
    if (!r.ok) throw new Error(`${r.status} ${await r.text()}`);
    const st = await r.json();
    $("banner").classList.add("hidden");
    if (st.read_error) { $("banner").textContent = "cannot read the log: " + st.read_error; $("banner").classList.remove("hidden"); }
    if (st.version !== version) {
      version = st.version;
      showTiles(st);
      showMapNote(st);
      showDrift(st);
      showThrows(st);
      document.body.dataset.version = st.version;
      document.body.dataset.lastSeq = String(st.last_seq);
    } else {
      showTiles(st);
    }
    if (st.figures_version !== figuresVersion) {
      figuresVersion = st.figures_version;
      refreshFigures(st.figures_version);
      document.body.dataset.figuresVersion = st.figures_version;
    }
  } catch (err) {
    const b = $("banner");
    b.textContent = "dashboard unreachable (the run or the dashboard has stopped?): " + err.message;
    b.classList.remove("hidden");
    $("status").textContent = "disconnected";
    $("status").className = "status down";
  } finally {
    setTimeout(tick, POLL_MS);
  }
}

tick();
