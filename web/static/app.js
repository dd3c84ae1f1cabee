// fleet-energy dashboard: live pages by server push (Server-Sent Events), the robot's traces with a
// time range and event markers, the surface's refresh, pin and frontier chart, the configuration
// form. Plain browser JavaScript, no build step; uPlot (vendored) draws the charts.
"use strict";

const STALE_MS = 5000;

function fmtTime(ms) {
  return new Date(ms).toLocaleTimeString();
}

function ago(ms) {
  if (!ms) return "never";
  const s = Math.max(0, Math.round((Date.now() - ms) / 1000));
  if (s < 60) return `${s} s ago`;
  if (s < 3600) return `${Math.round(s / 60)} min ago`;
  if (s < 86400) return `${Math.round(s / 3600)} h ago`;
  return new Date(ms).toLocaleString();
}

function fixed(v, digits, unit) {
  return v === null || v === undefined ? "–" : `${Number(v).toFixed(digits)}${unit ? " " + unit : ""}`;
}

function mhz(khz) {
  return khz === null || khz === undefined ? "–" : `${Math.round(khz / 1000)} MHz`;
}

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

document.querySelectorAll(".time[data-ms]").forEach((e) => {
  e.textContent = new Date(Number(e.dataset.ms)).toLocaleString();
});
function refreshAges() {
  document.querySelectorAll("[data-seen-ms]").forEach((e) => {
    const ms = Number(e.dataset.seenMs);
    e.textContent = e.id === "latest" ? ago(ms) : `last seen ${ago(ms)}`;
  });
}
refreshAges();
setInterval(refreshAges, 1000);

// A select that submits its form when it changes: here, not in an inline handler, which the
// pages' Content-Security-Policy forbids.
document.querySelectorAll("select[data-autosubmit]").forEach((e) => {
  e.addEventListener("change", () => e.form.submit());
});

async function api(method, path, body, headers = {}) {
  const opts = { method, credentials: "same-origin", headers: { ...headers } };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path, opts);
  let data = null;
  try { data = await r.json(); } catch (_) { data = null; }
  return { status: r.status, data };
}

// Server push with a visible connection state: `document.body.dataset.connection` is `live`,
// `stale` (no heartbeat for STALE_MS) or `lost` (the connection failed; the browser retries).
function live(url, handlers) {
  const banner = document.getElementById("connection");
  let lastBeat = Date.now();
  let lostAt = null;
  function show(state, text) {
    document.body.dataset.connection = state;
    banner.hidden = state === "live";
    banner.textContent = text || "";
    document.querySelectorAll(".badge.on, .badge.stale").forEach((b) => {
      b.classList.toggle("stale", state !== "live");
      b.classList.toggle("on", state === "live");
    });
  }
  const source = new EventSource(url);
  source.addEventListener("open", () => {
    lastBeat = Date.now();
    if (lostAt !== null && handlers.reopen) handlers.reopen();
    lostAt = null;
    show("live");
  });
  source.addEventListener("error", () => {
    if (lostAt === null) lostAt = Date.now();
    show("lost", `Connection to the server lost at ${fmtTime(lostAt)}: the figures below are stale. Reconnecting…`);
  });
  source.addEventListener("heartbeat", () => {
    lastBeat = Date.now();
    if (document.body.dataset.connection !== "live" && lostAt === null) show("live");
  });
  for (const [name, fn] of Object.entries(handlers)) {
    if (name === "reopen") continue;
    source.addEventListener(name, (ev) => {
      lastBeat = Date.now();
      fn(JSON.parse(ev.data));
    });
  }
  setInterval(() => {
    const quiet = Date.now() - lastBeat;
    if (lostAt === null && quiet > STALE_MS) {
      show("stale", `No update from the server for ${Math.round(quiet / 1000)} s: the figures below may be stale.`);
    }
  }, 1000);
  document.body.dataset.connection = "connecting";
  return source;
}

// Fleet page: the table, the totals and the attention counts follow the page of the fleet the
// server pushes (the page's own query: filter, order, page): whole first (`fleet`), then what
// changed (`fleet_changes`: the totals, the changed robots, the ids gone, the order if it moved).
const fleetTable = document.querySelector("table[data-live=fleet]");
if (fleetTable) {
  const body = fleetTable.querySelector("tbody");
  const badge = (text) => el("span", { class: "badge drift", text });
  const row = (r) => {
    const why = r.attention || [];
    const state = el("td", { "data-label": "state" },
      el("span", { class: `badge ${r.online ? "on" : "off"}`, text: r.online ? "online" : "offline" }),
      ` ${r.phase || ""}`);
    if (why.includes("fallback")) state.append(" ", badge("fallback"));
    if (why.includes("losing_events")) state.append(" ", badge("losing events"));
    if (r.drift && r.drift.length) {
      state.append(" ", el("a", { class: "badge drift", href: `/robots/${encodeURIComponent(r.id)}/config`, text: "drift", title: r.drift.join(", ") }));
    }
    if (!r.online) state.append(" ", el("span", { class: "seen", "data-seen-ms": String(r.last_seen_ms || 0) }));
    const cell = (label, text) => el("td", { "data-label": label, text });
    return el("tr", { "data-robot": r.id, class: r.online ? "" : "offline" },
      el("td", { "data-label": "robot", class: "key" }, el("a", { href: `/robots/${encodeURIComponent(r.id)}`, text: r.id })),
      state,
      cell("app", r.app || ""),
      cell("entropy", fixed(r.entropy_bits, 2, "bit")),
      cell("CPU", mhz(r.freq_khz)),
      cell("speed", fixed(r.speed_mps, 2, "m/s")),
      cell("J/m (1 min)", fixed(r.j_per_m_last_minute, 2)),
      cell("throughput", fixed(r.throughput, 3)),
      cell("energy today", `${((r.energy_today_j || 0) / 1000).toFixed(1)} kJ`));
  };
  // The server sums the fleet's figures (`totals`, `attention`); the page shows them as sent.
  const shown = ({ totals, attention, matched, page, pages }) => {
    document.getElementById("online-count").textContent = `${totals.online} / ${totals.robots}`;
    document.getElementById("energy-today").textContent = `${(totals.energy_today_j / 1000).toFixed(1)} kJ`;
    document.getElementById("distance-today").textContent = `${totals.distance_today_m.toFixed(1)} m`;
    document.getElementById("jpm-today").textContent = fixed(totals.j_per_m_today, 2);
    for (const a of document.querySelectorAll("#attention a[data-attention]")) {
      const n = attention ? attention[a.dataset.attention] : undefined;
      if (n === undefined) continue;
      a.querySelector(".count").textContent = String(n);
      a.classList.toggle("alert", n > 0);
    }
    const m = document.getElementById("matched");
    if (m && matched !== undefined) {
      const of = matched !== totals.robots ? ` of ${totals.robots}` : "";
      m.textContent = `${matched} robot${matched === 1 ? "" : "s"}${of}, page ${page} of ${pages}`;
    }
    const none = document.getElementById("no-robots");
    if (none) none.hidden = totals.robots > 0;
    fleetTable.dataset.updates = String(Number(fleetTable.dataset.updates || 0) + 1);
    refreshAges();
  };
  const query = fleetTable.dataset.query || "";
  live(`/api/v1/stream/fleet${query ? `?${query}` : ""}`, {
    fleet(view) {
      body.replaceChildren(...view.robots.map(row));
      shown(view);
    },
    fleet_changes(changes) {
      const rows = new Map([...body.children].map((tr) => [tr.dataset.robot, tr]));
      for (const id of changes.removed) {
        rows.get(id)?.remove();
        rows.delete(id);
      }
      for (const r of changes.changed) {
        const fresh = row(r);
        const old = rows.get(r.id);
        if (old && old.isConnected) old.replaceWith(fresh);
        else body.append(fresh);
        rows.set(r.id, fresh);
      }
      // The page's order, as the server sorted it, when it moved.
      if (changes.order) body.replaceChildren(...changes.order.map((id) => rows.get(id)).filter(Boolean));
      shown(changes);
    },
  });
}

function cssVar(name, fallback) {
  return getComputedStyle(document.documentElement).getPropertyValue(name).trim() || fallback;
}

// A uPlot plugin drawing controller events as vertical lines.
function markers(times) {
  return {
    hooks: {
      draw: [(u) => {
        const { ctx } = u;
        const { left, top, width, height } = u.bbox;
        ctx.save();
        ctx.strokeStyle = cssVar("--warn", "#b9770e");
        ctx.lineWidth = 1;
        ctx.setLineDash([4, 3]);
        for (const t of times) {
          const x = Math.round(u.valToPos(t, "x", true));
          if (x < left || x > left + width) continue;
          ctx.beginPath();
          ctx.moveTo(x, top);
          ctx.lineTo(x, top + height);
          ctx.stroke();
        }
        ctx.restore();
      }],
    },
  };
}

function chart(e, series, opts) {
  const axisColour = cssVar("--fg", "#1c2833");
  const grid = { stroke: cssVar("--line", "#d5d8dc"), width: 1 };
  const axis = { stroke: axisColour, grid, ticks: grid };
  const options = {
    width: Math.max(280, e.clientWidth - 16 || 600), height: 200,
    scales: Object.assign({ x: { time: true } }, opts.scales || {}),
    series: [{}].concat(series.map((s) => ({ label: s.label, stroke: s.color, width: s.width || 2, scale: "y", spanGaps: false }))),
    axes: [axis, Object.assign({ scale: "y" }, axis)],
    plugins: opts.plugins || [],
  };
  const u = new uPlot(options, [[]].concat(series.map(() => [])), e);
  window.addEventListener("resize", () => u.setSize({ width: Math.max(280, e.clientWidth - 16), height: options.height }));
  return u;
}

// Robot page: traces over a chosen range; live ranges grow by server push.
const traces = document.getElementById("traces");
if (traces) {
  const robot = traces.dataset.robot;
  const path = `/api/v1/robots/${encodeURIComponent(robot)}`;
  const eventTimes = [];
  const plug = [markers(eventTimes)];
  const charts = {
    freq: chart(document.getElementById("chart-freq"), [{ label: "CPU MHz", color: "#7d3c98" }], { plugins: plug }),
    power: chart(document.getElementById("chart-power"), [
      { label: "CPU W", color: "#c0392b" }, { label: "motor W", color: "#2471a3" },
      { label: "base W", color: "#7b7d7d" }, { label: "total W", color: cssVar("--fg", "#1c2833"), width: 2.5 },
    ], { plugins: plug }),
    jpm: chart(document.getElementById("chart-jpm"), [{ label: "J/m", color: "#d35400" }], { plugins: plug }),
    thr: chart(document.getElementById("chart-throughput"), [{ label: "throughput", color: "#1e8449" }],
      { plugins: plug, scales: { y: { range: [0, 1.05] } } }),
    entropy: chart(document.getElementById("chart-entropy"), [{ label: "entropy bits", color: "#b9770e" }], { plugins: plug }),
    speed: chart(document.getElementById("chart-speed"), [{ label: "speed m/s", color: "#148f77" }], { plugins: plug }),
  };
  // Columns: t (s), MHz, CPU, motor, base, total, J/m, throughput, entropy, speed.
  let cols = [[], [], [], [], [], [], [], [], [], []];
  let range = { live: true, span: 900000 };
  const events = document.querySelector("#events tbody");
  const num = (v) => (v === null || v === undefined ? null : Number(v));
  function push(p) {
    const parts = [p.cpu_w, p.motor_w, p.base_w];
    const total = parts.every((x) => x !== null && x !== undefined) ? parts.reduce((a, b) => a + b, 0) : null;
    const row = [p.t_ms / 1000, p.freq_khz == null ? null : p.freq_khz / 1000, num(p.cpu_w), num(p.motor_w), num(p.base_w), total,
      num(p.j_per_m), num(p.throughput), num(p.entropy_bits), num(p.speed_mps)];
    row.forEach((v, i) => cols[i].push(v));
  }
  function draw() {
    const c = cols;
    charts.freq.setData([c[0], c[1]]);
    charts.power.setData([c[0], c[2], c[3], c[4], c[5]]);
    charts.jpm.setData([c[0], c[6]]);
    charts.thr.setData([c[0], c[7]]);
    charts.entropy.setData([c[0], c[8]]);
    charts.speed.setData([c[0], c[9]]);
    document.getElementById("points").textContent = String(c[0].length);
    traces.dataset.points = String(c[0].length);
  }
  function addEvents(list) {
    for (const ev of list) {
      eventTimes.push(ev.t_ms / 1000);
      events.prepend(el("tr", {},
        el("td", { "data-label": "time", text: fmtTime(ev.t_ms) }),
        el("td", { "data-label": "event", text: ev.kind }),
        el("td", { "data-label": "detail", class: "wrap", text: ev.detail })));
    }
    while (events.children.length > 50) events.lastChild.remove();
    traces.dataset.events = String(eventTimes.length);
  }
  function bounds() {
    if (range.live) {
      const to = Date.now() + 1000;
      return { from: to - range.span, to };
    }
    return { from: range.from, to: range.to };
  }
  async function load() {
    const { from, to } = bounds();
    const step = Math.max(1000, Math.ceil((to - from) / 600));
    const r = await api("GET", `${path}/telemetry?from=${from}&to=${to}&step=${step}`);
    cols = [[], [], [], [], [], [], [], [], [], []];
    if (r.status === 200 && Array.isArray(r.data)) r.data.forEach(push);
    eventTimes.length = 0;
    events.replaceChildren();
    // The newest 200 events of the range (the list is newest first; the traces draw oldest first).
    const e = await api("GET", `${path}/events?from=${from}&to=${to}&limit=200`);
    if (e.status === 200 && Array.isArray(e.data?.items)) addEvents(e.data.items.slice().reverse());
    draw();
  }
  function trim() {
    if (!range.live) return;
    const cut = (Date.now() - range.span) / 1000;
    let n = 0;
    while (n < cols[0].length && cols[0][n] < cut) n += 1;
    if (n > 0) cols = cols.map((c) => c.slice(n));
  }
  live(`${path}/stream`, {
    telemetry(points) {
      if (!range.live) return;
      points.forEach(push);
      trim();
      traces.dataset.pushed = String(Number(traces.dataset.pushed) + points.length);
      draw();
    },
    state(v) {
      document.getElementById("phase").textContent = `${v.controller || "–"} · ${v.phase || "–"}`;
      if (v.freq_khz) document.getElementById("current").textContent = `${mhz(v.freq_khz)}, ${fixed(v.speed_mps, 2, "m/s")}`;
      const badge = document.getElementById("online");
      badge.textContent = v.online ? "online" : "offline";
      badge.className = `badge ${v.online ? "on" : "off"}`;
      if (v.t_ms) document.getElementById("latest").dataset.seenMs = String(v.t_ms);
    },
    events(list) {
      if (range.live) { addEvents(list); draw(); }
    },
    reopen() { load(); },
  });
  const form = document.getElementById("range");
  const buttons = form.querySelectorAll("button[data-range]");
  function mark(active) { buttons.forEach((b) => b.classList.toggle("active", b === active)); }
  buttons.forEach((b) => b.addEventListener("click", () => {
    range = { live: true, span: Number(b.dataset.range) };
    mark(b);
    load();
  }));
  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    const from = Date.parse(document.getElementById("range-from").value);
    const to = Date.parse(document.getElementById("range-to").value);
    if (!(from < to)) {
      document.getElementById("range-to").setCustomValidity("the end must be after the start");
      document.getElementById("range-to").reportValidity();
      return;
    }
    document.getElementById("range-to").setCustomValidity("");
    range = { live: false, from, to };
    mark(null);
    load();
  });
  mark(buttons[0]);
  load();
}

// Surface page: the frontier chart, the survey button, live refresh and the pin.
function frontierChart() {
  const frontier = document.getElementById("chart-frontier");
  if (!frontier) return;
  frontier.querySelectorAll(".uplot").forEach((u) => u.remove());
  const points = JSON.parse(frontier.dataset.frontier || "[[],[]]");
  const axis = { stroke: cssVar("--fg", "#1c2833"), grid: { stroke: cssVar("--line", "#d5d8dc"), width: 1 } };
  new uPlot({
    width: Math.max(280, frontier.clientWidth - 16 || 600), height: 240,
    scales: { x: { time: false } }, axes: [axis, axis],
    series: [{ label: "speed m/s" }, { label: "J/m on the frontier", stroke: "#c0392b", width: 2, points: { size: 7 } }],
  }, points, frontier);
}
frontierChart();
const surfaceLive = document.getElementById("surface-live");
if (surfaceLive) {
  let selected = null;
  function bindCells() {
    surfaceLive.querySelectorAll("td[data-pinnable]").forEach((td) => {
      if (selected && td.dataset.freq === selected.freq && td.dataset.speed === selected.speed) td.classList.add("selected");
      td.addEventListener("click", () => {
        surfaceLive.querySelectorAll("td.selected").forEach((x) => x.classList.remove("selected"));
        td.classList.add("selected");
        selected = { freq: td.dataset.freq, speed: td.dataset.speed };
        const pin = document.getElementById("pin");
        if (pin) {
          pin.disabled = false;
          pin.textContent = `Pin ${Math.round(Number(selected.freq) / 1000)} MHz, ${selected.speed} m/s`;
        }
      });
    });
  }
  bindCells();
  // The page refreshes its grid in place (a survey fills it in) while it is visible.
  setInterval(async () => {
    if (document.hidden) return;
    try {
      const r = await fetch(window.location.href, { credentials: "same-origin" });
      if (!r.ok) return;
      const doc = new DOMParser().parseFromString(await r.text(), "text/html");
      const fresh = doc.getElementById("surface-live");
      if (fresh) {
        surfaceLive.innerHTML = fresh.innerHTML;
        surfaceLive.dataset.refreshes = String(Number(surfaceLive.dataset.refreshes || 0) + 1);
        bindCells();
      }
      const chartData = doc.getElementById("chart-frontier");
      const frontier = document.getElementById("chart-frontier");
      if (chartData && frontier && chartData.dataset.frontier !== frontier.dataset.frontier) {
        frontier.dataset.frontier = chartData.dataset.frontier;
        frontierChart();
      }
    } catch (_) { /* the next refresh tries again */ }
  }, 3000);
  const robot = surfaceLive.dataset.robot;
  const pinState = document.getElementById("pin-state");
  async function putPin(pinned) {
    const r = await api("PUT", `/api/v1/robots/${encodeURIComponent(robot)}/config`, { pinned });
    if (r.status === 200) pinState.textContent = pinned ? "pinned" : "unpinned";
    else if (r.status === 202) pinState.textContent = "pending (robot offline)";
    else pinState.textContent = `refused: ${r.data ? r.data.detail : r.status}`;
  }
  const pin = document.getElementById("pin");
  if (pin) {
    pin.addEventListener("click", () => {
      if (selected) putPin({ freq_khz: Number(selected.freq), speed_mps: Number(selected.speed) });
    });
    document.getElementById("unpin").addEventListener("click", () => putPin(null));
  }
}
const survey = document.getElementById("survey");
if (survey) {
  survey.addEventListener("click", async () => {
    const state = document.getElementById("survey-state");
    const r = await api("POST", `/api/v1/robots/${encodeURIComponent(survey.dataset.robot)}/survey`);
    state.textContent = r.status === 202 ? " survey started: cells fill in as they are measured" : ` ${r.data ? r.data.detail : r.status}`;
  });
}

// Configuration page: "accept what the robot runs" makes the reported values the desired ones.
const accept = document.getElementById("accept-reported");
if (accept) {
  accept.addEventListener("click", async () => {
    // The version the page showed: what changed since is not accepted blindly (412).
    const r = await api("POST", `/api/v1/robots/${encodeURIComponent(accept.dataset.robot)}/config/accept`,
      undefined, { "If-Match": `"${accept.dataset.version}"` });
    if (r.status === 200) location.reload();
    else if (r.status === 412) document.getElementById("drift-note").textContent = "the configuration changed since this page loaded: reload it";
    else document.getElementById("drift-note").textContent = `not accepted: ${r.data ? r.data.detail : r.status}`;
  });
}

// Configuration page: the form, with the server's field errors beside each field.
const form = document.getElementById("config-form");
if (form) {
  const pinFreq = document.getElementById("pinned_freq");
  const pinSpeed = document.getElementById("pinned_speed");
  const wasPinned = pinFreq.value !== "" && pinSpeed.value !== "";
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    form.querySelectorAll(".error").forEach((e) => { e.textContent = ""; });
    const body = {};
    for (const e of form.querySelectorAll("input[name], select[name]")) {
      if (e.disabled || e.value === "") continue;
      // The server names each field's kind; a value that is not one is sent as typed, so the
      // server's 422 names it.
      const kind = e.dataset.kind;
      if (kind === "text") body[e.name] = e.value;
      else if (kind === "integer") body[e.name] = /^-?\d+$/.test(e.value) ? Number(e.value) : e.value;
      else body[e.name] = isNaN(Number(e.value)) ? e.value : Number(e.value);
    }
    const state = document.getElementById("config-state");
    if ((pinFreq.value === "") !== (pinSpeed.value === "")) {
      document.getElementById("error-pinned").textContent = "choose both a frequency and a speed, or neither";
      state.className = "state invalid";
      state.textContent = "invalid";
      return;
    }
    if (pinFreq.value !== "") body.pinned = { freq_khz: Number(pinFreq.value), speed_mps: Number(pinSpeed.value) };
    else if (wasPinned) body.pinned = null;
    state.className = "state pending";
    state.textContent = "pending";
    const r = await api("PUT", `/api/v1/robots/${encodeURIComponent(form.dataset.robot)}/config`, body);
    if (r.status === 200) {
      state.className = "state applied";
      state.textContent = "applied";
    } else if (r.status === 202 && r.data && r.data.outcome === "drift") {
      state.className = "state drift";
      state.textContent = `drift: the robot runs other ${r.data.drift.join(", ")}; pushed again`;
    } else if (r.status === 202) {
      state.className = "state pending";
      state.textContent = "pending (robot offline)";
    } else {
      state.className = "state rejected";
      state.textContent = r.status === 422 ? "invalid" : "rejected";
      for (const f of (r.data && r.data.fields) || []) {
        const target = document.getElementById(`error-${f.field.startsWith("pinned") ? "pinned" : f.field}`);
        if (target) target.textContent = f.message;
      }
      if (r.status !== 422 && r.data) state.textContent = `rejected: ${r.data.detail}`;
    }
  });
}
