// The page's client of the Foxglove WebSocket protocol (JSON text ops, binary message data:
// opcode 1, u32 subscription id, u64 log time, payload), written against its specification
// (foxglove.websocket.v1; foxglove-sdk names the same protocol foxglove.sdk.v1).
"use strict";

const WINDOW_S = 20;          // seconds of history per plot
const DEFAULT_PLOTS = ["p_cyl", "p_pump", "x_fork"];
const BOOL_LABEL = {open_wire: "open wire", short: "short", stuck: "stuck"};

const live = window.hilLive = {
  info: null, ws: null, channels: {}, subs: {}, last: {}, state: null, params: {},
  series: {}, plots: {}, factor: {}, received: 0, events: [],
};

function el(tag, attrs, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function send(obj) {
  if (live.ws && live.ws.readyState === 1) { live.ws.send(JSON.stringify(obj)); return true; }
  return false;
}

// a change asked while the connection is down is sent once it is up again
const pending = [];
function setParameter(name, value) {
  const req = {op: "setParameters", parameters: [{name, value}], id: "page-" + Date.now()};
  if (!send(req)) pending.push(req);
}

// ---- plots
// shown in bar rather than Pa; every other unit as the rig gives it (SI)
const DISPLAY = {Pa: ["bar", 1e-5]};

function addPlot(name) {
  if (live.plots[name]) return;
  const si = (live.info.channel_units || {})[name] || "";
  const [unit, factor] = DISPLAY[si] || [si, 1];
  live.series[name] = [[], []];
  live.factor[name] = factor;
  const div = el("div", {id: "plot-" + name});
  document.getElementById("plots").appendChild(div);
  live.plots[name] = new uPlot({
    width: 720, height: 180, title: `${name}${unit ? " [" + unit + "]" : ""}`,
    scales: {x: {time: false}},
    axes: [{label: "t [s]"}, {size: 70}],
    series: [{label: "t [s]"}, {label: name, stroke: "#1f77b4", width: 1.5}],
  }, live.series[name], div);
}

function removePlot(name) {
  const p = live.plots[name];
  if (!p) return;
  p.destroy();
  document.getElementById("plot-" + name).remove();
  delete live.plots[name];
  delete live.series[name];
}

function onPlant(rec) {
  for (const [n, v] of Object.entries(rec.channels || {})) live.last[n] = v;
  for (const [n, v] of Object.entries(rec.inputs || {})) live.last[n] = v;
  for (const [n, s] of Object.entries(live.series)) {
    const v = live.last[n];
    if (v === undefined) continue;
    s[0].push(rec.t); s[1].push(v * live.factor[n]);
    while (s[0].length && s[0][0] < rec.t - WINDOW_S) { s[0].shift(); s[1].shift(); }
  }
}

function redraw() {
  for (const [n, p] of Object.entries(live.plots)) p.setData(live.series[n]);
  setTimeout(() => requestAnimationFrame(redraw), 100);
}

// ---- bench state, faults, parameters
function onState(st) {
  live.state = st;
  const s = document.getElementById("st-state");
  s.textContent = st.state === "safe" ? (st.ever_active ? "safe state (watchdog)" : "safe state (no ECU yet)") : "running";
  s.className = st.state === "safe" ? "safe" : "active";
  document.getElementById("st-watchdog").textContent =
    `${st.cycles_without_command} of ${st.watchdog_cycles} cycles without a command`;
  document.getElementById("st-t").textContent = `${st.t.toFixed(2)} s (cycle ${st.k})`;
  document.getElementById("st-frames").textContent = `${st.frames_in} / ${st.frames_out}`;
  document.getElementById("st-rejected").textContent = st.rejected;
  document.getElementById("st-overruns").textContent = st.overruns;
  const f = [];
  for (const [ch, kinds] of Object.entries(st.faults || {}))
    for (const [k, v] of Object.entries(kinds)) f.push(`${ch}: ${k.replace("_", " ")}${v === null ? "" : " " + v}`);
  document.getElementById("st-faults").textContent = f.length ? f.join(", ") : "none";
  document.getElementById("st-faults").className = f.length ? "safe" : "";
}

function onParams(list) {
  for (const p of list) {
    live.params[p.name] = p.value;
    const b = document.getElementById("param-" + p.name.replaceAll(".", "-"));
    if (!b) continue;
    if (b.tagName === "BUTTON") b.classList.toggle("fault-on", p.value === true);
    else if (document.activeElement !== b) b.value = p.value;
  }
}

function buildControls() {
  const params = live.info.parameters || {};
  const faults = document.getElementById("faults");
  const table = document.getElementById("params");
  const rows = {}, prow = {};
  for (const [name, p] of Object.entries(params)) {
    const id = "param-" + name.replaceAll(".", "-");
    if (p.type === "bool" && p.kind) {
      if (!rows[p.channel]) {
        rows[p.channel] = el("div", {}, p.channel + ": ");
        faults.appendChild(rows[p.channel]);
      }
      const b = el("button", {id, "data-param": name}, BOOL_LABEL[p.kind] || p.kind);
      b.onclick = () => setParameter(name, !(live.params[name] === true));
      rows[p.channel].appendChild(b);
    } else {
      // one table row per channel (or parameter group): label, then an input per kind
      const group = p.channel || name.split(".").slice(0, -1).join(".");
      if (!prow[group]) {
        prow[group] = el("tr");
        prow[group].appendChild(el("td", {}, group));
        table.appendChild(prow[group]);
      }
      const td = el("td", {}, (p.kind || name.split(".").pop()) + " ");
      const inp = el("input", {id, size: 9, "data-param": name, title: `${name} [${p.unit || ""}]`});
      inp.value = p.value;
      inp.onchange = () => setParameter(name, p.type === "number" ? parseFloat(inp.value) : inp.value);
      td.appendChild(inp);
      prow[group].appendChild(td);
    }
  }
  onParams(Object.entries(params).map(([name, p]) => ({name, value: p.value})));
  const chooser = document.getElementById("chooser");
  for (const n of [...(live.info.channels || []), ...(live.info.inputs || [])]) {
    const cb = el("input", {type: "checkbox", id: "choose-" + n});
    cb.checked = DEFAULT_PLOTS.includes(n);
    cb.onchange = () => (cb.checked ? addPlot(n) : removePlot(n));
    const lab = el("label", {}, " " + n + " ");
    lab.prepend(cb);
    chooser.appendChild(lab);
    if (cb.checked) addPlot(n);
  }
}

function onEvent(rec) {
  live.events.push(rec);
  const rest = Object.entries(rec).filter(([k]) => k !== "t" && k !== "kind")
    .map(([k, v]) => `${k}=${typeof v === "object" ? JSON.stringify(v) : v}`).join(" ");
  const line = el("div", {}, `${rec.t.toFixed(3)} s  ${rec.kind} ${rest}`);
  const box = document.getElementById("events");
  if (live.events.length === 1) box.textContent = "";
  box.prepend(line);
  while (box.childNodes.length > 200) box.lastChild.remove();
}

// ---- the protocol
// the plant state thinned for plotting (hil.live.server PAGE_TOPIC), not the full rate
const HANDLERS = {"/plant/state/plot": onPlant, "/bench/state": onState, "/events": onEvent};
const decoder = new TextDecoder();

// the run's token, from this page's URL fragment (http://HOST:PORT/#token=...: a browser
// never sends a fragment), passed on in the WebSocket's URL; without it the bench is read-only
const TOKEN = new URLSearchParams(location.hash.slice(1)).get("token");

function connect() {
  const query = TOKEN ? "?token=" + encodeURIComponent(TOKEN) : "";
  const ws = live.ws = new WebSocket(`ws://${location.hostname}:${live.info.ws_port}/${query}`,
                                     ["foxglove.sdk.v1", "foxglove.websocket.v1"]);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => {
    document.getElementById("conn").textContent = "connected (" + ws.protocol + ")";
    live.subs = {};
    while (pending.length) send(pending.shift());
    send({op: "subscribeParameterUpdates", parameterNames: Object.keys(live.info.parameters || {})});
    send({op: "getParameters", parameterNames: [], id: "page-init"});
  };
  ws.onclose = (ev) => {
    live.closes = (live.closes || 0) + 1;
    live.lastClose = `${ev.code} ${ev.reason}`;
    document.getElementById("conn").textContent = "disconnected; retrying ...";
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") {
      const m = JSON.parse(ev.data);
      if (m.op === "serverInfo") {
        // a server that offers no parameters: this page watches, it does not steer
        live.steering = (m.capabilities || []).includes("parameters");
        if (!live.steering) {
          document.getElementById("conn").textContent += ", read-only" +
            (TOKEN ? "" : " (no token in this page's URL)");
          for (const e of document.querySelectorAll("[data-param]")) e.disabled = true;
        }
      } else if (m.op === "advertise") {
        const subs = [];
        for (const c of m.channels) {
          live.channels[c.id] = c;
          if (HANDLERS[c.topic]) {
            const id = Object.keys(live.subs).length + 1;
            live.subs[id] = HANDLERS[c.topic];
            subs.push({id, channelId: c.id});
          }
        }
        if (subs.length) send({op: "subscribe", subscriptions: subs});
      } else if (m.op === "parameterValues") {
        onParams(m.parameters);
      }
      return;
    }
    const dv = new DataView(ev.data);
    if (dv.getUint8(0) !== 1) return;                   // 1: message data
    const handler = live.subs[dv.getUint32(1, true)];
    live.received++;
    if (handler) handler(JSON.parse(decoder.decode(new Uint8Array(ev.data, 13))));
  };
}

fetch("live.json").then((r) => r.json()).then((info) => {
  live.info = info;
  document.getElementById("profile").textContent = `${info.profile || ""} (${info.rig || ""})`;
  buildControls();
  connect();
  redraw();
});
