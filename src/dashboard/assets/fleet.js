// nxt-learn fleet page: every brick's arena, sensors and gap, and the Q-table once when the
// bricks share one agent (one per brick when not). Every string from the files goes into the
// page with textContent, never as HTML.
"use strict";

// The Q-table `t` as rows of states, greedy action outlined, plus the greedy action's name.
function qTable(t, tab, states, actions, current) {
  const q = tab.q || [], policy = tab.policy || [];
  const flat = q.flat();
  const lo = flat.length ? Math.min(...flat) : 0, hi = flat.length ? Math.max(...flat) : 0;
  t.replaceChildren();
  const head = el("tr");
  head.appendChild(el("th", "state", "state"));
  actions.forEach((a) => head.appendChild(el("th", a)));
  head.appendChild(el("th", "greedy action"));
  t.appendChild(head);
  states.forEach((s, i) => {
    const tr = el("tr");
    const th = el("th", s, "state");
    if (current.includes(i)) th.classList.add("current");
    tr.appendChild(th);
    actions.forEach((_, a) => {
      const v = q[i] ? q[i][a] : undefined;
      const td = el("td", v === undefined ? "–" : v.toFixed(3));
      if (v !== undefined) td.style.background = heat(v, lo, hi);
      if (policy[i] === a) td.classList.add("greedy");
      tr.appendChild(td);
    });
    const g = policy[i];
    tr.appendChild(el("td", g === undefined ? "–" : actions[g] !== undefined ? actions[g] : g, "policy"));
    t.appendChild(tr);
  });
}

// The median of a histogram frame ({x: bin starts, y: counts, width_ms}).
function median(h) {
  if (!h || !h.n) return null;
  let seen = 0;
  for (let i = 0; i < h.y.length; i++) {
    seen += h.y[i];
    if (seen * 2 >= h.n) return h.x[i] + h.width_ms / 2;
  }
  return null;
}

const cards = new Map();

function card(name) {
  if (cards.has(name)) return cards.get(name);
  const s = el("section");
  s.dataset.brick = name;
  const h = el("h2");
  const title = el("span");
  const port = el("span", "", "muted");
  h.append(title, " ", port);
  const canvas = el("canvas");
  canvas.width = 360; canvas.height = 250;
  canvas.style.width = "100%";
  const sensors = el("div", "", "gauges");
  const gap = el("div", "", "gauges");
  const table = el("table");
  s.append(h, canvas, sensors, gap, table);
  $("bricks").appendChild(s);
  const c = { s, title, port, canvas, sensors, gap, table };
  cards.set(name, c);
  return c;
}

function renderBrick(b, shared) {
  const v = b.view, c = card(b.name);
  c.title.textContent = `${b.name}: step ${v.steps}`;
  c.port.textContent = `${b.port}${v.ended ? ", ended" : ""}${v.paused ? ", paused" : ""}`;
  drawArena(c.canvas, v, { pad: 8, wall: 2, path: 1 });
  const l = v.last;
  const states = v.states || [], actions = v.actions || [];
  const name = (s) => (states[s] !== undefined ? states[s] : s);
  if (l) {
    const bump = (on) => (on ? "pressed" : "free");
    c.sensors.textContent =
      `bumpers ${bump(l.left_bumper)} / ${bump(l.right_bumper)}, sonar ${l.sonar_cm === 255 ? "no echo" : l.sonar_cm + " cm"}, ` +
      `wheels ${l.left_delta}° / ${l.right_delta}°; in ${name(l.state)} chose ` +
      `${actions[l.action] !== undefined ? actions[l.action] : l.action}, reward ${l.reward.toFixed(2)}`;
  } else {
    c.sensors.textContent = (v.notices || []).join("; ") || "no step yet";
  }
  const g = v.hist && v.hist.sense_to_act;
  const m = median(g);
  c.gap.textContent = m === null ? "sense-to-act gap: –" : `sense-to-act gap: median ${m.toFixed(1)} ms over ${g.n} steps, ${v.overruns} overruns`;
  c.table.classList.toggle("hidden", shared);
  if (!shared) qTable(c.table, v, states, actions, l ? [l.state] : []);
}

let last = null;

function render(f) {
  last = f;
  $("task").textContent = f.task;
  $("share").textContent = f.share;
  $("count").textContent = String(f.bricks.length);
  const badge = $("badge-run");
  badge.textContent = f.ended ? "ended" : "running";
  badge.classList.toggle("stopped", !!f.ended);
  const shared = !!f.shared;
  f.bricks.forEach((b) => renderBrick(b, shared));
  $("shared-panel").classList.toggle("hidden", !shared);
  if (shared) {
    const first = f.bricks.find((b) => b.view.states) || f.bricks[0];
    const states = (first && first.view.states) || [], actions = (first && first.view.actions) || [];
    const current = f.bricks.filter((b) => b.view.last).map((b) => b.view.last.state);
    qTable($("shared-q"), f.shared, states, actions, current);
    $("shared-updates").textContent = `${f.shared.updates} updates from ${f.bricks.length} bricks`;
    $("shared-notice").textContent = f.shared.notice || "";
  }
}

function start() {
  const es = new EventSource(`/events?token=${encodeURIComponent(token)}`);
  es.onmessage = (e) => {
    try { render(JSON.parse(e.data)); } catch (err) { $("reply").textContent = `bad frame: ${err}`; }
  };
  es.onerror = () => {
    if (last && last.ended) es.close();
    $("reply").textContent = last && last.ended ? "fleet ended" : "connection lost, retrying…";
  };
}

start();
