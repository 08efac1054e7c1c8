"use strict";
// vdock console: status over Server-Sent Events, the camera as MJPEG, commands by POST.
// Plain DOM and canvas; nothing is fetched from anywhere but this robot.

const $ = (id) => document.getElementById(id);
const HISTORY_S = 30;
const COLOURS = {Blind: "#6e7681", Aiming: "#2f6fd6", Adistance: "#1f8fbf", Atangent: "#8957e5",
  Around: "#bf4b8a", Parking: "#d29922", Gate: "#b08800", Backout: "#9e6a03", Reposition: "#9e6a03",
  Docked: "#1f6f35", Undocked: "#1f6f35", Failed: "#8e1f1b", Cancelled: "#57606a", Stopped: "#8e1f1b",
  Idle: "#30363d"};
const history = [];
let lastSeq = -1;

const fmt = (v, d = 1) => (v === null || v === undefined ? "–" : Number(v).toFixed(d));

function message(text, isError) {
  const m = $("message");
  m.textContent = text;
  m.className = isError ? "message error" : "message";
}

async function post(kind) {
  try {
    const r = await fetch(`/api/${kind}`, {method: "POST", headers: {"Content-Type": "application/json"},
      body: JSON.stringify({client: "console"})});
    const j = await r.json().catch(() => ({}));
    message(r.ok ? `${kind}: accepted` : `${kind}: ${r.status} ${j.error || ""}`, !r.ok);
  } catch (e) {
    message(`${kind}: ${e}`, true);
  }
}

function renderTimeline(st) {
  const tl = st.timeline || [];
  const box = $("timeline"), list = $("timeline-list");
  box.replaceChildren();
  list.replaceChildren();
  if (!tl.length) return;
  const t0 = tl[0].t_s, span = Math.max(st.t_s - t0, 1e-3);
  tl.forEach((seg, i) => {
    const end = i + 1 < tl.length ? tl[i + 1].t_s : st.t_s;
    const d = document.createElement("div");
    d.style.width = `${Math.max(100 * (end - seg.t_s) / span, 0.5)}%`;
    d.style.background = COLOURS[seg.state] || "#57606a";
    d.textContent = seg.state;
    d.title = `${seg.state} from ${(seg.t_s - t0).toFixed(1)} s`;
    box.appendChild(d);
    const li = document.createElement("li");
    li.textContent = `${seg.state} at ${(seg.t_s - t0).toFixed(1)} s`;
    list.appendChild(li);
  });
}

function drawDial(angle, commanded) {
  const c = $("dial"), g = c.getContext("2d");
  const cx = c.width / 2, cy = c.height - 12, r = c.height - 24;
  g.clearRect(0, 0, c.width, c.height);
  g.strokeStyle = "#444c56"; g.lineWidth = 8;
  g.beginPath(); g.arc(cx, cy, r, Math.PI, 2 * Math.PI); g.stroke();
  const needle = (deg, colour, width) => {
    if (deg === null || deg === undefined) return;
    const a = -Math.PI / 2 - (deg * Math.PI) / 180;  // > 0 looks left
    g.strokeStyle = colour; g.lineWidth = width;
    g.beginPath(); g.moveTo(cx, cy); g.lineTo(cx + r * Math.cos(a), cy + r * Math.sin(a)); g.stroke();
  };
  needle(commanded, "#8b949e", 2);
  needle(angle, "#58a6ff", 4);
  g.fillStyle = "#e6e6e6"; g.font = "12px system-ui"; g.textAlign = "center";
  g.fillText(`servo ${fmt(angle)} deg`, cx, cy - r / 2.4);
  g.fillStyle = "#8b949e"; g.fillText("left", 16, cy); g.fillText("right", c.width - 18, cy);
}

function drawChart(st) {
  const c = $("chart"), g = c.getContext("2d");
  const w = c.width, h = c.height, pad = 46, padRight = 80, half = (h - 30) / 2;
  g.clearRect(0, 0, w, h);
  const tEnd = st.t_s, tStart = tEnd - HISTORY_S;
  const x = (t) => pad + ((t - tStart) / HISTORY_S) * (w - pad - padRight);
  const panel = (top, key, ref, lo, hi, colour, label, refLabel) => {
    const y = (v) => top + half - ((v - lo) / (hi - lo)) * half;
    g.strokeStyle = "#30363d"; g.lineWidth = 1; g.strokeRect(pad, top, w - pad - padRight, half);
    g.fillStyle = "#8b949e"; g.font = "11px system-ui"; g.textAlign = "right";
    g.fillText(String(hi), pad - 4, top + 10); g.fillText(String(lo), pad - 4, top + half);
    g.textAlign = "left"; g.fillStyle = colour; g.fillText(label, pad + 6, top + 12);
    if (ref !== null && ref !== undefined) {
      g.setLineDash([6, 4]); g.strokeStyle = "#d29922";
      g.beginPath(); g.moveTo(pad, y(ref)); g.lineTo(w - padRight, y(ref)); g.stroke(); g.setLineDash([]);
      g.fillStyle = "#d29922"; g.fillText(`${refLabel} ${fmt(ref)}`, w - padRight + 4, y(ref) + 4);
    }
    g.strokeStyle = colour; g.lineWidth = 2; g.beginPath();
    let pen = false;
    for (const p of history) {
      const v = p[key];
      if (v === null || v === undefined) { pen = false; continue; }
      const yy = y(Math.min(hi, Math.max(lo, v)));
      if (pen) g.lineTo(x(p.t), yy); else g.moveTo(x(p.t), yy);
      pen = true;
    }
    g.stroke();
  };
  const dlMax = Math.max(200, Math.ceil(Math.max(...history.map((p) => p.dl || 0)) / 50) * 50);
  panel(4, "uB", st.u0_px, 0, 640, "#58a6ff", "u_B (px)", "u_0");
  panel(20 + half, "dl", st.l_set_px, 0, dlMax, "#3fb950", "dl (px)", "l_set");
  g.fillStyle = "#8b949e"; g.textAlign = "center";
  g.fillText(`last ${HISTORY_S} s of loop time`, w / 2, h - 2);
}

function render(st) {
  if (st.seq < lastSeq) return;  // an older answer than one already shown
  const fresh = st.seq > lastSeq;
  lastSeq = st.seq;
  const s = $("state");
  s.textContent = st.state;
  s.className = "state " + (st.state === "Docked" || st.state === "Undocked" ? "good"
    : ["Failed", "Stopped"].includes(st.state) ? "bad" : st.active ? "moving" : "");
  $("docked").textContent = st.docked ? "docked" : "not docked";
  $("docked").className = st.docked ? "pill on" : "pill";
  const banner = $("banner");
  const alert = st.fault ? `FAULT: ${st.fault}` : !st.loop.alive ? `the loop is not running${st.loop.crash ? ": " + st.loop.crash : ""}` : "";
  banner.hidden = !alert;
  banner.textContent = alert;
  const healthy = !st.fault && st.loop.alive;
  $("btn-dock").disabled = !(healthy && !st.active && !st.docked);
  $("btn-undock").disabled = !(healthy && !st.active && st.docked);
  $("btn-cancel").disabled = !st.active;
  const f = st.features || {}, cmd = st.command || {}, fb = st.feedback || {};
  $("servo").textContent = fmt(st.servo_deg);
  $("cmd-servo").textContent = fmt(cmd.servo_deg);
  $("cmd-v").textContent = fmt(cmd.v_cm_s);
  $("cmd-w").textContent = fmt(cmd.w_rad_s, 3);
  $("fb-v").textContent = fmt(fb.v_cm_s);
  $("fb-w").textContent = fmt(fb.w_rad_s, 3);
  $("contact").textContent = fb.contact ? "yes" : "no";
  $("bf").textContent = f.B_f === null || f.B_f === undefined ? "–" : f.B_f ? "yes" : "no";
  $("ul").textContent = fmt(f.u_L); $("ub").textContent = fmt(f.u_B); $("ur").textContent = fmt(f.u_R);
  $("dl").textContent = fmt(f.dl); $("lset").textContent = fmt(st.l_set_px);
  const lp = st.loop;
  $("loop").textContent = `${fmt(lp.rate_hz, 0)} Hz, latency p50 ${fmt(lp.latency_p50_ms, 2)} / p99 ${fmt(lp.latency_p99_ms, 2)} ms, ${lp.deadline_misses} deadline misses`;
  const res = st.result, r = $("result");
  if (res) {
    r.textContent = `last ${res.mission}: ${res.outcome}${res.reason ? " (" + res.reason + ")" : ""}${res.detail ? ": " + res.detail : ""}`;
    r.className = "result " + (res.outcome === "docked" || res.outcome === "undocked" ? "good" : "bad");
  } else {
    r.textContent = "no docking yet";
    r.className = "result";
  }
  if (fresh) history.push({t: st.t_s, uB: f.u_B, dl: f.dl});
  while (history.length && history[0].t < st.t_s - HISTORY_S) history.shift();
  renderTimeline(st);
  drawDial(st.servo_deg, cmd.servo_deg);
  drawChart(st);
}

function link(up) {
  $("link").textContent = up ? "live" : "connection lost";
  $("link").className = up ? "pill on" : "pill down";
}

function connect() {
  const es = new EventSource("/api/status/stream");
  es.onmessage = (e) => { link(true); render(JSON.parse(e.data)); };
  es.onerror = () => link(false);  // EventSource reconnects by itself
}

// A poll a second keeps serve.deadman_s from stopping a docking while this page is open.
async function poll() {
  try {
    const r = await fetch("/api/status");
    if (r.ok) render(await r.json());
  } catch (e) {
    link(false);
  }
}

$("btn-dock").addEventListener("click", () => post("dock"));
$("btn-undock").addEventListener("click", () => post("undock"));
$("btn-cancel").addEventListener("click", () => post("cancel"));
$("btn-stop").addEventListener("click", () => post("stop"));
document.addEventListener("keydown", (e) => { if (e.key === "Escape") post("stop"); });
$("camera").addEventListener("error", () => setTimeout(() => { $("camera").src = `/api/camera.mjpg?${Date.now()}`; }, 1000));
connect();
poll();
setInterval(poll, 1000);
