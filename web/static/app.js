// fleet-energy dashboard: live traces, the surface's frontier chart, the configuration form.
// Plain browser JavaScript, no build step; uPlot (vendored) draws the charts.
"use strict";

function fmtTime(ms) {
  return new Date(ms).toLocaleTimeString();
}

document.querySelectorAll(".time[data-ms]").forEach((el) => {
  el.textContent = new Date(Number(el.dataset.ms)).toLocaleString();
});

// A select that submits its form when it changes: here, not in an inline handler, which the
// pages' Content-Security-Policy forbids.
document.querySelectorAll("select[data-autosubmit]").forEach((el) => {
  el.addEventListener("change", () => el.form.submit());
});

async function api(method, path, body) {
  const opts = { method, credentials: "same-origin", headers: {} };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path, opts);
  let data = null;
  try { data = await r.json(); } catch (_) { data = null; }
  return { status: r.status, data };
}

function chart(el, series, height) {
  const width = Math.max(300, el.clientWidth || 600);
  const opts = {
    width, height: height || 220,
    scales: { x: { time: true } },
    series: [{}].concat(series.map((s) => ({ label: s.label, stroke: s.color, width: 2, scale: s.scale || "y" }))),
    axes: [{}, { scale: "y" }].concat(series.some((s) => s.scale === "y2") ? [{ scale: "y2", side: 1 }] : []),
  };
  const data = [[]].concat(series.map(() => []));
  const u = new uPlot(opts, data, el);
  window.addEventListener("resize", () => u.setSize({ width: Math.max(300, el.clientWidth), height: opts.height }));
  return u;
}

// Robot page: live traces.
const traces = document.getElementById("traces");
if (traces) {
  const robot = traces.dataset.robot;
  const power = chart(document.getElementById("chart-power"), [
    { label: "CPU W", color: "#c0392b" }, { label: "motor W", color: "#2471a3" },
  ]);
  const speed = chart(document.getElementById("chart-speed"), [{ label: "speed m/s", color: "#1e8449" }]);
  const thr = chart(document.getElementById("chart-throughput"), [
    { label: "throughput", color: "#7d3c98" }, { label: "entropy bits", color: "#b9770e", scale: "y2" },
  ]);
  const events = document.querySelector("#events tbody");
  async function refresh() {
    const to = Date.now() + 1000;
    const r = await api("GET", `/api/v1/robots/${robot}/telemetry?from=${to - 600000}&to=${to}&step=1000`);
    if (r.status === 200 && Array.isArray(r.data)) {
      const t = r.data.map((p) => p.t_ms / 1000);
      power.setData([t, r.data.map((p) => p.cpu_w), r.data.map((p) => p.motor_w)]);
      speed.setData([t, r.data.map((p) => p.speed_mps)]);
      thr.setData([t, r.data.map((p) => p.throughput), r.data.map((p) => p.entropy_bits)]);
      document.getElementById("points").textContent = String(r.data.length);
      traces.dataset.points = String(r.data.length);
    }
    const v = await api("GET", `/api/v1/robots/${robot}`);
    if (v.status === 200 && v.data) {
      document.getElementById("phase").textContent = `${v.data.controller || "–"} · ${v.data.phase || "–"}`;
      if (v.data.freq_khz) {
        document.getElementById("current").textContent = `${(v.data.freq_khz / 1000).toFixed(0)} MHz, ${v.data.speed_mps} m/s`;
      }
    }
    const e = await api("GET", `/api/v1/robots/${robot}/events?from=${Date.now() - 3600000}`);
    if (e.status === 200 && Array.isArray(e.data)) {
      events.replaceChildren(...e.data.slice(-20).reverse().map((ev) => {
        const tr = document.createElement("tr");
        for (const text of [fmtTime(ev.t_ms), ev.kind, ev.detail]) {
          const td = document.createElement("td");
          td.textContent = text;
          tr.appendChild(td);
        }
        return tr;
      }));
    }
  }
  refresh();
  setInterval(refresh, 2000);
}

// Surface page: frontier chart and the survey button.
const frontier = document.getElementById("chart-frontier");
if (frontier) {
  const points = JSON.parse(frontier.dataset.frontier || "[[],[]]");
  const opts = {
    width: Math.max(300, frontier.clientWidth || 600), height: 240,
    scales: { x: { time: false } },
    series: [{ label: "speed m/s" }, { label: "J/m on the frontier", stroke: "#c0392b", width: 2, points: { size: 7 } }],
  };
  new uPlot(opts, points, frontier);
}
const survey = document.getElementById("survey");
if (survey) {
  survey.addEventListener("click", async () => {
    const state = document.getElementById("survey-state");
    const r = await api("POST", `/api/v1/robots/${survey.dataset.robot}/survey`);
    state.textContent = r.status === 202 ? " survey started: cells fill in as they are measured" : ` ${r.data ? r.data.detail : r.status}`;
  });
}

// Configuration page: the form, with the server's field errors beside each field.
const form = document.getElementById("config-form");
if (form) {
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    form.querySelectorAll(".error").forEach((e) => { e.textContent = ""; });
    const body = {};
    for (const el of form.querySelectorAll("input, select")) {
      if (el.disabled || el.value === "") continue;
      // The server names each field's kind; a value that is not one is sent as typed, so the
      // server's 422 names it.
      const kind = el.dataset.kind;
      if (kind === "text") body[el.name] = el.value;
      else if (kind === "integer") body[el.name] = /^-?\d+$/.test(el.value) ? Number(el.value) : el.value;
      else body[el.name] = isNaN(Number(el.value)) ? el.value : Number(el.value);
    }
    const state = document.getElementById("config-state");
    state.className = "state pending";
    state.textContent = "pending";
    const r = await api("PUT", `/api/v1/robots/${form.dataset.robot}/config`, body);
    if (r.status === 200) {
      state.className = "state applied";
      state.textContent = "applied";
    } else if (r.status === 202) {
      state.className = "state pending";
      state.textContent = "pending (robot offline)";
    } else {
      state.className = "state rejected";
      state.textContent = r.status === 422 ? "invalid" : "rejected";
      for (const f of (r.data && r.data.fields) || []) {
        const el = document.getElementById(`error-${f.field}`);
        if (el) el.textContent = f.message;
      }
      if (r.status !== 422 && r.data) state.textContent = `rejected: ${r.data.detail}`;
    }
  });
}
