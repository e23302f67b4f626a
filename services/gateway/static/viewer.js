// l2s viewer: the pages of /ui. Plain browser JavaScript (no libraries, no build step).
// Data: the gateway's JSON (GET /suites, /runs, /ui/api/...) and Server-Sent Events for
// live suites and runs. The run page draws SVG in metres (y up) and moves a time slider.
"use strict";

const CLASSES = ["feasible", "invalid", "kinematic", "boundary", "obstacle"];
const COLOURS = {feasible: "#2a9d8f", invalid: "#8d99ae", kinematic: "#e9c46a",
                 boundary: "#f4a261", obstacle: "#e63946"};
const SVGNS = "http://www.w3.org/2000/svg";
const $ = (sel) => document.querySelector(sel);

function el(tag, attrs = {}, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}
function svg(tag, attrs = {}) {
  const e = document.createElementNS(SVGNS, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  return e;
}
function link(href, text) { const a = el("a", {href}); a.textContent = text; return a; }
function td(content, cls) {
  const c = el("td", cls ? {class: cls} : {});
  if (content instanceof Node) c.appendChild(content); else c.textContent = content ?? "";
  return c;
}
const pct = (v) => (v === null || v === undefined) ? "" : (100 * v).toFixed(1) + " %";
const num = (v, d = 2) => (v === null || v === undefined) ? "" : Number(v).toFixed(d);
const when = (ts) => ts ? new Date(ts * 1000).toLocaleString() : "";
const pathId = () => decodeURIComponent(location.pathname.split("/").filter(Boolean).pop());

async function getJSON(url) {
  const r = await fetch(url, {cache: "no-store"});
  if (!r.ok) throw new Error(`${url}: ${r.status} ${await r.text()}`);
  return r.json();
}
function showError(err) {
  const p = el("p", {class: "note", id: "error"}, String(err));
  p.style.color = "#e63946";
  $("main").prepend(p);
}

// ------------------------------------------------------------------------ suites list
async function homePage() {
  const body = $("#suites tbody");
  async function refresh() {
    const suites = await getJSON("/ui/api/suites");
    body.replaceChildren();
    for (const s of suites) {
      const total = Object.values(s.progress).reduce((a, b) => a + b, 0);
      const ended = (s.progress.finished || 0) + (s.progress.failed || 0);
      const tr = el("tr", {"data-suite": s.id});
      tr.append(td(link(`/ui/suites/${s.id}`, s.id.slice(0, 12))), td(`${s.suite} seed ${s.seed}`),
                td(s.settings.join(", ")), td(`${total} (n = ${s.n})`),
                td(`${ended} / ${total} ended`), td(when(s.created_at)));
      body.appendChild(tr);
    }
    $("#empty").hidden = suites.length > 0;
  }
  await refresh();
  setInterval(() => refresh().catch(() => {}), 2000);
}

// -------------------------------------------------------------------------- runs list
function runRow(r) {
  const tr = el("tr", {"data-run": r.id});
  tr.append(td(link(`/ui/runs/${r.id}`, r.id.slice(0, 12))), td(r.setting),
            td(r.scenario_name || ""), td(r.status, `status-${r.status}`), td(r.outcome || ""));
  return tr;
}
async function runsPage() {
  const body = $("#runs tbody");
  async function refresh() {
    const status = $("#filter").value;
    const runs = await getJSON("/runs?limit=1000" + (status ? `&status=${status}` : ""));
    body.replaceChildren();
    for (const r of runs.reverse()) {
      const tr = runRow(r);
      tr.append(td(r.keep_candidates ? "stored" : ""), td(when(r.created_at)));
      body.appendChild(tr);
    }
    $("#empty").hidden = runs.length > 0;
  }
  $("#filter").addEventListener("change", () => refresh());
  await refresh();
  setInterval(() => refresh().catch(() => {}), 2000);
}

// ------------------------------------------------------------------------------ suite
async function suitePage() {
  const id = pathId();
  $("#crumb").textContent = `suite ${id.slice(0, 12)}`;
  const tbody = $("#table tbody"), runsBody = $("#runs tbody");
  async function drawRuns() {
    const runs = await getJSON(`/runs?limit=1000&suite_id=${id}`);
    runsBody.replaceChildren(...runs.map(runRow));
  }
  function draw(st) {
    $("#title").textContent = `Suite ${id.slice(0, 12)}: ${st.settings.join(", ")} on ${st.n} ` +
      `${st.suite} scenarios (seed ${st.seed})`;
    const ended = (st.progress.finished || 0) + (st.progress.failed || 0);
    $("#bar").style.width = `${(100 * ended / Math.max(st.total, 1)).toFixed(1)}%`;
    $("#progress").textContent = `${ended} / ${st.total} runs ended` +
      Object.entries(st.progress).map(([k, v]) => `, ${v} ${k}`).join("") + (st.done ? " (done)" : "");
    tbody.replaceChildren();
    for (const row of st.table) {
      const tr = el("tr", {"data-setting": row.setting});
      tr.append(td(row.setting), td(row.episodes), td(pct(row.success_rate)),
                td(pct(row.success_rate_no_fallback)), td(pct(row.collision_rate)),
                td(pct(row.boundary_rate)), td(pct(row.timelimit_rate)),
                td(pct(row.planner_failure_rate)), td(pct(row.error_rate)),
                td(num(row.samples_per_cycle, 1)), td(pct(row.feasible_share)),
                td(pct(row.fallback_cycle_rate)), td(num(row.runtime_ms.median, 3)),
                td(num(row.runtime_ms.p95, 3)));
      tbody.appendChild(tr);
    }
    $("#notable").hidden = st.table.length > 0;
    document.body.dataset.done = st.done ? "1" : "0";
  }
  const es = new EventSource(`/ui/api/suites/${id}/events`);
  es.addEventListener("suite", (e) => { draw(JSON.parse(e.data)); drawRuns().catch(() => {}); });
  es.addEventListener("end", () => es.close());
  es.onerror = () => { if (es.readyState === EventSource.CLOSED) showError("suite stream closed"); };
}

// -------------------------------------------------------------------------------- run
function boxPoints(x, y, psi, length, width) {
  const c = Math.cos(psi), s = Math.sin(psi), hl = length / 2, hw = width / 2;
  return [[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]]
    .map(([a, b]) => `${(x + c * a - s * b).toFixed(2)},${(y + s * a + c * b).toFixed(2)}`).join(" ");
}
const pts = (xy) => xy.map((p) => `${p[0]},${p[1]}`).join(" ");

async function runPage() {
  const id = pathId();
  const view = $("#view"), slider = $("#slider");
  const st = {scene: null, meta: null, replay: null, live: [], cands: new Map(),
              candCycles: new Set(), step: 0, timer: null, es: null, liveEvents: 0};

  const sceneData = await getJSON(`/ui/api/runs/${id}/scene`);
  st.scene = sceneData.scene;
  st.meta = sceneData.run;
  drawStatic();
  drawLegend();
  setMeta(st.meta);
  if (st.meta.suite_id) {
    $("#suite-link").href = `/ui/suites/${st.meta.suite_id}`;
    $("#suite-link").textContent = `suite ${st.meta.suite_id.slice(0, 12)}`;
  }
  $("#crumb").textContent = `run ${id.slice(0, 12)}`;

  if (["finished", "failed"].includes(st.meta.status)) await loadReplay();
  else startLive();

  slider.addEventListener("input", () => { $("#follow").checked = false; render(+slider.value); });
  $("#zoom").addEventListener("change", () => render(st.step));
  $("#play").addEventListener("click", togglePlay);

  function setMeta(m) {
    $("#title").textContent = `${m.setting} on ${m.scenario_name || "?"}`;
    const status = el("span", {id: "status", class: `status-${m.status}`}, m.status);
    const parts = [`run ${m.id}, status `, status];
    if (m.outcome) parts.push(`, outcome ${m.outcome}` + (m.reason ? ` (${m.reason})` : ""));
    parts.push(m.keep_candidates ? ", candidate sets stored" : ", no candidate sets stored");
    $("#meta").replaceChildren(...parts.map((p) => typeof p === "string" ? document.createTextNode(p) : p));
  }

  function drawStatic() {
    const lanes = $("#lanes"), goal = $("#goal");
    for (const ln of st.scene.lanes) {
      lanes.appendChild(svg("polygon", {class: "lane", points: pts(ln.right.concat([...ln.left].reverse())),
                                        "vector-effect": "non-scaling-stroke", "stroke-width": 1}));
    }
    lanes.appendChild(svg("polyline", {class: "reference", points: pts(st.scene.reference),
                                       "vector-effect": "non-scaling-stroke", "stroke-width": 1}));
    goal.appendChild(svg("polygon", {class: "goal", points: pts(st.scene.goal)}));
  }

  function drawLegend() {
    const items = CLASSES.map((c) => `<span><i style="background:${COLOURS[c]}"></i>${c}` +
                                     ` <b id="count-${c}"></b></span>`);
    items.push(`<span><i style="background:#1d3557"></i>chosen</span>`,
               `<span><i style="background:#9b5de5"></i>proposal</span>`,
               `<span><i style="background:#e76f51"></i>ego, executed path</span>`,
               `<span><i style="background:#457b9d"></i>obstacles</span>`);
    $("#legend").innerHTML = items.join("");
  }

  async function loadReplay() {
    st.replay = await getJSON(`/ui/api/runs/${id}/replay`);
    st.meta = st.replay.run;
    setMeta(st.meta);
    st.candCycles = new Set(st.replay.candidate_cycles);
    const n = (st.replay.trajectory.t || []).length;
    slider.max = Math.max(n - 1, 0);
    view.dataset.mode = "replay";
    view.dataset.steps = String(n);
    $("#follow-label").hidden = true;
    render(Math.min(st.step, Math.max(n - 1, 0)));
  }

  function startLive() {
    view.dataset.mode = "live";
    const es = st.es = new EventSource(`/ui/api/runs/${id}/events`);
    es.addEventListener("status", (e) => { st.meta = JSON.parse(e.data); setMeta(st.meta); });
    es.addEventListener("plan", (e) => {
      const p = JSON.parse(e.data);
      if (!p.ok) return;
      st.live[p.cycle] = p;
      st.liveEvents += 1;
      view.dataset.liveEvents = String(st.liveEvents);
      const step = p.cycle * st.meta.replan_steps;
      if (step > +slider.max) slider.max = step;
      if ($("#follow").checked) render(step);
    });
    es.addEventListener("candidates", (e) => {
      const c = JSON.parse(e.data);
      st.cands.set(c.cycle, c);
      st.candCycles.add(c.cycle);
      if (Math.floor(st.step / st.meta.replan_steps) === c.cycle) render(st.step);
    });
    es.addEventListener("end", () => { es.close(); loadReplay().catch(showError); });
    render(0);
  }

  function togglePlay() {
    if (st.timer) { clearInterval(st.timer); st.timer = null; $("#play").textContent = "Play"; return; }
    if (+slider.value >= +slider.max) render(0);
    $("#play").textContent = "Pause";
    st.timer = setInterval(() => {
      if (st.step >= +slider.max) { togglePlay(); return; }
      render(st.step + 1);
    }, 1000 * st.scene.dt);      // real time
  }

  // the ego at a step: the stored trajectory, else (live) the latest plan at or before it
  function egoAt(step) {
    const tr = st.replay && st.replay.trajectory;
    if (tr && tr.x && tr.x.length) {
      const i = Math.min(step, tr.x.length - 1);
      return [tr.x[i], tr.y[i], tr.psi[i], tr.v[i]];
    }
    for (let c = Math.floor(step / st.meta.replan_steps); c >= 0; c--) if (st.live[c]) return st.live[c].ego;
    const e = st.scene.ego;
    return [e.x, e.y, e.psi, e.v];
  }
  function trailTo(step) {
    const tr = st.replay && st.replay.trajectory;
    if (tr && tr.x && tr.x.length) {
      const out = [];
      for (let i = 0; i <= Math.min(step, tr.x.length - 1); i++) out.push([tr.x[i], tr.y[i]]);
      return out;
    }
    return st.live.filter((p) => p && p.cycle * st.meta.replan_steps <= step).map((p) => p.ego.slice(0, 2));
  }

  function camera(ego) {
    const z = $("#zoom").value, rect = view.getBoundingClientRect();
    const aspect = rect.height > 0 ? rect.height / rect.width : 0.4;
    let cx, cy, w;
    if (z === "all") {
      const b = st.scene.bounds;
      w = Math.max(b[2] - b[0], (b[3] - b[1]) / aspect) + 10;
      cx = (b[0] + b[2]) / 2; cy = (b[1] + b[3]) / 2;
    } else {
      w = +z;
      cx = ego[0] + 0.3 * w * Math.cos(ego[2]); cy = ego[1] + 0.3 * w * Math.sin(ego[2]);
    }
    const h = w * aspect;
    view.setAttribute("viewBox", `${(cx - w / 2).toFixed(2)} ${(-cy - h / 2).toFixed(2)} ${w.toFixed(2)} ${h.toFixed(2)}`);
  }

  function render(step) {
    step = Math.max(0, Math.min(step, +slider.max || 0));
    st.step = step;
    slider.value = step;
    const cycle = Math.floor(step / st.meta.replan_steps);
    view.dataset.step = String(step);
    view.dataset.cycle = String(cycle);
    $("#time").textContent = `t = ${(step * st.scene.dt).toFixed(1)} s, cycle ${cycle}`;
    const ego = egoAt(step);
    camera(ego);
    // obstacles present at this step
    const obs = $("#obstacles");
    obs.replaceChildren();
    for (const o of st.scene.obstacles) {
      const i = o.static ? 0 : step - o.first_step;   // a static obstacle: one pose, always
      if (i < 0 || i >= o.poses.length) continue;
      const [x, y, psi] = o.poses[i];
      obs.appendChild(svg("polygon", {class: "obstacle", "data-id": o.id, points: boxPoints(x, y, psi, o.length, o.width),
                                      "vector-effect": "non-scaling-stroke", "stroke-width": 1}));
    }
    $("#ego").replaceChildren(svg("polygon", {class: "ego", points: boxPoints(ego[0], ego[1], ego[2], st.scene.ego.length, st.scene.ego.width),
                                              "vector-effect": "non-scaling-stroke", "stroke-width": 1}));
    $("#trail").replaceChildren(svg("polyline", {class: "trail", points: pts(trailTo(step)),
                                                 "vector-effect": "non-scaling-stroke", "stroke-width": 2}));
    drawCycle(cycle);
  }

  function cycleInfo(cycle) {
    const rec = (st.replay && st.replay.cycles[cycle]) || st.live[cycle];
    const rows = [];
    if (rec) {
      rows.push(["cycle", cycle], ["chosen class", rec.chosen_class || ""], ["fallback", rec.fallback || ""],
                ["planner time [ms]", num(rec.runtime_ms, 3)]);
      for (const c of CLASSES) if (rec.counts && c in rec.counts) rows.push([`${c} candidates`, rec.counts[c]]);
    }
    $("#cycle tbody").replaceChildren(...rows.map(([k, v]) => { const tr = el("tr"); tr.append(td(k), td(v)); return tr; }));
  }

  async function drawCycle(cycle) {
    cycleInfo(cycle);
    // unset until this cycle is drawn: what waits on it must not read an earlier cycle's set
    // while this one's candidates are still being fetched
    view.dataset.candidates = "";
    const candG = $("#cands"), chosenG = $("#chosen"), note = $("#cand-note");
    let c = st.cands.get(cycle);
    if (!c && st.candCycles.has(cycle)) {
      try { c = await getJSON(`/ui/api/runs/${id}/candidates/${cycle}`); st.cands.set(cycle, c); }
      catch (err) { c = null; }
      if (Math.floor(st.step / st.meta.replan_steps) !== cycle) return;   // the slider moved on
    }
    candG.replaceChildren();
    chosenG.replaceChildren();
    for (const k of CLASSES) { const b = $(`#count-${k}`); if (b) b.textContent = ""; }
    if (c) {
      const counts = {};
      // the failed classes first, so the feasible ones are drawn on top of them
      const order = c.xy.map((_, i) => i).sort((a, b) => (c.classes[a] === 0) - (c.classes[b] === 0));
      for (const i of order) {
        const cls = CLASSES[c.classes[i]];
        counts[cls] = (counts[cls] || 0) + 1;
        candG.appendChild(svg("polyline", {class: `cand ${cls}`, points: pts(c.xy[i]), stroke: COLOURS[cls],
                                           "vector-effect": "non-scaling-stroke", "stroke-width": 1}));
      }
      chosenG.appendChild(svg("polyline", {class: "chosen", points: pts(c.chosen),
                                           "vector-effect": "non-scaling-stroke", "stroke-width": 3}));
      if (c.proposal !== null && c.proposal !== undefined) {    // on top: often the chosen one
        chosenG.appendChild(svg("polyline", {class: "proposal", points: pts(c.xy[c.proposal]),
                                             "vector-effect": "non-scaling-stroke", "stroke-width": 2.5}));
      }
      for (const [k, v] of Object.entries(counts)) $(`#count-${k}`).textContent = `(${v})`;
      note.textContent = `${c.xy.length} candidates of ${c.setting} at cycle ${cycle}` +
        (c.fallback !== "none" ? `; the chosen plan came from the ${c.fallback} fallback` : "");
      view.dataset.candidates = String(c.xy.length);
    } else {
      const live = st.live[cycle];
      if (live && live.chosen) {
        chosenG.appendChild(svg("polyline", {class: "chosen", points: pts(live.chosen),
                                             "vector-effect": "non-scaling-stroke", "stroke-width": 3}));
      }
      view.dataset.candidates = "0";
      note.textContent = st.meta.keep_candidates
        ? `no candidate set stored for cycle ${cycle}`
        : "This run was submitted without \"store_candidates\": its executed trajectory is shown, no candidate sets.";
    }
  }
}

// ------------------------------------------------------------------------------- main
const PAGES = {home: homePage, runs: runsPage, suite: suitePage, run: runPage};
window.addEventListener("DOMContentLoaded", () => {
  const page = PAGES[document.body.dataset.page];
  if (page) page().catch(showError);
});
