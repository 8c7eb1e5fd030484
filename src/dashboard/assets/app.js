// nxt-learn dashboard. Every string that comes from the run (task, state and action names,
// config text, messages) goes into the page with textContent or as an attribute value, never as
// HTML. Charts are uPlot (vendored, see vendor/README.md).
"use strict";

function setText(id, text) {
  const e = $(id);
  const t = String(text);
  if (e.textContent !== t) e.textContent = t;
}

// ---- charts ---------------------------------------------------------------------------
const charts = {};

function chartWidth(id) {
  return Math.max(300, $(id).parentElement.clientWidth - 26);
}

function lineChart(id, label, color) {
  const opts = {
    width: chartWidth(id), height: 180,
    legend: { show: false },
    scales: { x: { time: false } },
    series: [{}, { label, stroke: color, width: 2 }],
    axes: [{ label: "step" }, {}],
  };
  return new uPlot(opts, [[], []], $(id));
}

function barChart(id, label, color) {
  const bars = uPlot.paths && uPlot.paths.bars ? uPlot.paths.bars({ size: [0.9, 40], align: 1 }) : undefined;
  const opts = {
    width: chartWidth(id), height: 180,
    legend: { show: false },
    scales: { x: { time: false } },
    series: [{}, { label, stroke: color, fill: color + "88", paths: bars, points: { show: false } }],
    axes: [{ label: "ms" }, { label: "steps" }],
  };
  return new uPlot(opts, [[], []], $(id));
}

function initCharts() {
  charts.reward = lineChart("chart-reward", "avg reward", "#1f6fb2");
  charts.period = barChart("chart-period", "period", "#2e7d32");
  charts.observe = barChart("chart-observe", "observe", "#c77700");
  charts.s2a = barChart("chart-s2a", "sense to act", "#6a1b9a");
}

// ---- tables -----------------------------------------------------------------------------
function table(id, f, cell) {
  const t = $(id);
  const states = f.states || [], actions = f.actions || [];
  const rows = states.length, cols = actions.length;
  // Rebuild the skeleton only when the layout changes; then update cells in place.
  if (t.dataset.layout !== `${rows}x${cols}` || t.dataset.names !== JSON.stringify([states, actions])) {
    t.replaceChildren();
    const head = el("tr");
    head.appendChild(el("th", "state", "state"));
    actions.forEach((a) => head.appendChild(el("th", a)));
    if (id === "policy") head.appendChild(el("th", "greedy action"));
    t.appendChild(head);
    states.forEach((s) => {
      const tr = el("tr");
      tr.appendChild(el("th", s, "state"));
      actions.forEach(() => tr.appendChild(el("td")));
      if (id === "policy") tr.appendChild(el("td", "", "policy"));
      t.appendChild(tr);
    });
    t.dataset.layout = `${rows}x${cols}`;
    t.dataset.names = JSON.stringify([states, actions]);
  }
  const trs = t.querySelectorAll("tr");
  for (let s = 0; s < rows; s++) {
    const tds = trs[s + 1].querySelectorAll("td");
    const th = trs[s + 1].querySelector("th");
    th.classList.toggle("current", !!(f.last && f.last.state === s));
    for (let a = 0; a < cols; a++) cell(tds[a], s, a);
    if (id === "policy") {
      const g = (f.policy || [])[s];
      tds[cols].textContent = g === undefined ? "–" : actions[g] !== undefined ? actions[g] : String(g);
    }
  }
}

function renderPolicy(f) {
  const q = f.q || [];
  const flat = q.flat();
  const lo = flat.length ? Math.min(...flat) : 0, hi = flat.length ? Math.max(...flat) : 0;
  table("policy", f, (td, s, a) => {
    const v = q[s] ? q[s][a] : undefined;
    td.textContent = v === undefined ? "–" : v.toFixed(3);
    td.style.background = v === undefined ? "" : heat(v, lo, hi);
    td.classList.toggle("greedy", (f.policy || [])[s] === a);
  });
}

function renderVisits(f) {
  const vis = f.visits || [];
  const hi = Math.max(1, ...vis.flat());
  table("visits", f, (td, s, a) => {
    const v = vis[s] ? vis[s][a] : 0;
    td.textContent = String(v);
    td.style.background = heat(Math.log1p(v), 0, Math.log1p(hi));
  });
}

// ---- arena ------------------------------------------------------------------------------
function renderArena(f) {
  const w = f.world;
  $("panel-arena").classList.toggle("hidden", !w);
  if (!w) return;
  setText("world-name", w.name);
  drawArena($("arena"), f, { pad: 10, wall: 3, path: 1.5 });
}

// ---- the rest ---------------------------------------------------------------------------
function renderSensors(f) {
  const l = f.last;
  $("g-left").classList.toggle("on", !!(l && l.left_bumper));
  $("g-right").classList.toggle("on", !!(l && l.right_bumper));
  if (!l) return;
  $("g-sonar").value = l.sonar_cm; setText("g-sonar-v", l.sonar_cm === 255 ? "no echo" : l.sonar_cm);
  $("g-ldelta").value = Math.abs(l.left_delta); setText("g-ldelta-v", l.left_delta);
  $("g-rdelta").value = Math.abs(l.right_delta); setText("g-rdelta-v", l.right_delta);
  const states = f.states || [], actions = f.actions || [];
  const name = (s) => (states[s] !== undefined ? states[s] : s);
  // The step chose its action in `state`; the sensors above are the step's end, which is
  // `state_after` and what the reward is computed from.
  setText("g-state", name(l.state));
  setText("g-action", actions[l.action] !== undefined ? actions[l.action] : l.action);
  setText("g-state-after", l.state_after === null || l.state_after === undefined ? "–" : name(l.state_after));
  setText("g-reward", l.reward.toFixed(2));
}

function list(id, items, text, empty) {
  const ul = $(id);
  ul.replaceChildren();
  if (!items.length && empty) ul.appendChild(el("li", empty, "muted"));
  items.forEach((it) => ul.appendChild(el("li", text(it))));
}

function renderLists(f) {
  list("configs", f.configs || [], (c) =>
    `v${c.version} from step ${c.step}` + (c.changes.length ? `: ${c.changes.join(", ")}` : " (as started)"));
  // The detail is the loader's message: file:line:column and what is wrong.
  list("rejected", f.rejected || [], (r) => `step ${r.step}: ${r.detail}`, "none");
  list("events", (f.events || []).slice().reverse(), (e) =>
    `step ${e.step}: ${e.event}` + (e.detail ? ` — ${e.detail}` : ""), "none yet");
  list("notices", f.notices || [], (n) => n);
  setText("config-text", f.config_text || "");
}

function renderCharts(f) {
  const r = f.reward_avg;
  charts.reward.setData([r.x, r.y]);
  setText("reward-window", `(last ${r.window} steps)`);
  const h = f.hist;
  const center = (hh) => hh.x.map((x) => x + (hh.width_ms || 0) / 2);
  charts.period.setData([center(h.period), h.period.y]);
  charts.observe.setData([center(h.observe), h.observe.y]);
  $("panel-s2a").classList.toggle("hidden", !h.sense_to_act.n);
  if (h.sense_to_act.n) charts.s2a.setData([center(h.sense_to_act), h.sense_to_act.y]);
  setText("overruns", `${f.overruns} over 275 ms`);
}

function renderHeader(f) {
  setText("task", f.task || "–");
  setText("port", f.port || "–");
  setText("step", f.steps);
  setText("updates", f.exploit_run ? "fixed policy" : f.updates);
  const run = $("badge-run");
  const state = f.stopped !== null || f.ended ? "stopped" : !f.started ? "waiting" : f.paused ? "paused" : "running";
  setText("badge-run", state);
  run.className = "badge " + (state === "running" ? "" : state);
  run.title = f.stopped || "";
  $("badge-exploit").classList.toggle("hidden", !f.exploit);
  $("badge-exploit").classList.add("exploit");
  const live = f.controls && f.started && f.stopped === null && !f.ended;
  ["btn-pause", "btn-exploit", "btn-save-stop", "btn-stop"].forEach((b) => ($(b).disabled = !live));
  $("btn-exploit").disabled = !live || f.exploit_run;
  $("buttons").title = f.controls ? "" : "this dashboard follows the run's files; start the run with --dashboard for the controls";
  setText("btn-pause", f.paused ? "resume" : "pause");
  setText("btn-exploit", f.exploit ? "exploit off" : "exploit on");
}

let last = null;
function render(f) {
  last = f;
  renderHeader(f);
  renderPolicy(f);
  renderVisits(f);
  renderArena(f);
  renderSensors(f);
  renderLists(f);
  renderCharts(f);
  document.body.dataset.steps = String(f.steps);
}

async function control(action) {
  setText("control-reply", "…");
  try {
    const r = await fetch(`/api/control/${action}?token=${encodeURIComponent(token)}`, { method: "POST" });
    setText("control-reply", r.ok ? `${action} sent` : `${action}: ${r.status} ${(await r.text()).trim()}`);
  } catch (e) {
    setText("control-reply", `${action}: ${e}`);
  }
}

function start() {
  initCharts();
  $("btn-pause").addEventListener("click", () => control("toggle-pause"));
  $("btn-exploit").addEventListener("click", () => control("toggle-exploit"));
  $("btn-save-stop").addEventListener("click", () => control("save-and-stop"));
  $("btn-stop").addEventListener("click", () => control("stop"));
  window.addEventListener("resize", () => {
    for (const [k, id] of [["reward", "chart-reward"], ["period", "chart-period"], ["observe", "chart-observe"], ["s2a", "chart-s2a"]]) {
      charts[k].setSize({ width: chartWidth(id), height: 180 });
    }
  });
  const es = new EventSource(`/events?token=${encodeURIComponent(token)}`);
  es.onmessage = (e) => {
    try { render(JSON.parse(e.data)); } catch (err) { setText("control-reply", `bad frame: ${err}`); }
  };
  es.onerror = () => {
    // The server closes once the run is over and its last frame is out: nothing to retry.
    const over = last && (last.ended || last.stopped !== null);
    if (last && last.ended) es.close();
    setText("control-reply", over ? "run ended" : "connection lost, retrying…");
  };
}

start();
