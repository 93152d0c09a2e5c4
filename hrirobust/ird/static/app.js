// ird-serve's page: draws the proposed environment and the plan under the designer's weights,
// re-plans as the sliders move, and accepts or undoes answers. All state lives on the server;
// every request names the round it is about, so a stale page is refused, never obeyed.
"use strict";

const $ = (id) => document.getElementById(id);
let world = null;      // geometry from /api/world
let open = null;       // the open round (/api/state)
let weights = {};      // the designer's current weights
let plan = null;       // last plan of the open round (/api/plan)
let why = null;        // posterior samples (/api/why)
let inflight = false, pending = false;
let t = 0, playing = true, lastFrame = null;
const HOLD = 0.8;      // seconds the animation rests at the end before it loops
const SAMPLE_COLOURS = ["#8e24aa", "#00897b", "#6d4c41"];
// one colour per thing drawn, used by the drawing, the legend and the labels alike
const COLOURS = {ego: "#fbc02d", cars: "#c62828", cones: "#ef6c00", violations: "#111111",
                 goal: "rgba(46,125,50,0.22)", wrong: "rgba(198,40,40,0.13)", offroad: "#bcaaa4", road: "#d9d9d9"};
window.COLOURS = COLOURS; window.SAMPLE_COLOURS = SAMPLE_COLOURS;
const FEATURE_HINTS = {
  speed: "speed: minus the squared gap to the goal speed",
  control: "control: minus the effort (steering and throttle squared)",
  lane: "lane: closeness to the goal lane's centre (a reward)",
  car: "car: minus the closeness to the other cars",
  obstacle: "obstacle: minus the closeness to the cones",
  fence: "fence: minus the distance driven past the fences' crash line",
};

async function api(path, body) {
  const opts = body === undefined ? {} : {
    method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body)};
  const r = await fetch(path, opts);
  let data = {};
  try { data = await r.json(); } catch (e) { data = {error: `the server answered ${r.status} without JSON`}; }
  if (!r.ok) { const err = new Error(data.error || `HTTP ${r.status}`); err.status = r.status; throw err; }
  return data;
}

function say(text, kind) {
  const m = $("message");
  m.textContent = text; m.dataset.kind = kind || "info"; m.hidden = !text;
}

function fmt(v) {
  if (!isFinite(v)) return String(v);
  const a = Math.abs(v);
  return a !== 0 && (a < 1e-3 || a >= 1e5) ? v.toExponential(2) : String(+v.toPrecision(4));
}

// --------------------------------------------------------------------------- round and state

async function refresh() {
  let st;
  try { st = await api("/api/state"); } catch (e) { say(`cannot reach the server: ${e.message}`, "error"); setTimeout(refresh, 2000); return; }
  $("designs").textContent = st.designs === null ? "" : `${st.designs} design(s) in ${st.history} (${st.mode})`;
  if (st.error) { say(st.error, "error"); document.body.dataset.phase = "stopped"; busy(false); return; }
  if (st.busy) {
    document.body.dataset.phase = "busy";
    busy(true, `${st.phase} (${st.busy_seconds.toFixed(1)} s)`);
    setTimeout(refresh, 300);
    return;
  }
  busy(false);
  // a new round, or the same number from a server started again since (its token differs)
  if (!open || st.round !== open.round || st.token !== open.token) openRound(st);
  else { open = st; $("undo").disabled = !st.can_undo; }
}

let busyNow = false;   // a proposal, an answer or an undo is in progress

function weightsValid() {
  // what the history file would take: every weight a positive finite number
  return !!open && open.names.every((n) => n === open.unit || (isFinite(weights[n]) && weights[n] > 0));
}

function syncButtons() {
  $("accept").disabled = busyNow || !open || !weightsValid();
  $("accept").title = weightsValid() ? "" : "every weight must be a positive number";
  for (const el of document.querySelectorAll("button.use")) el.disabled = busyNow || !open;
}

function busy(on, text) {
  busyNow = on;
  $("progress").hidden = !on;
  $("progress-text").textContent = text || "";
  $("undo").disabled = on || !open || !open.can_undo;
  for (const el of document.querySelectorAll("#weights input")) el.disabled = on || el.dataset.fixed === "1";
  syncButtons();
}

function openRound(st) {
  open = st; plan = null; why = null;
  $("plan").dataset.hash = ""; $("plan-summary").textContent = "planning…";
  $("round").textContent = `round ${st.round}`;
  $("round").dataset.round = st.round;
  const e = st.env;
  $("proposal-env").innerHTML = `<span style="color:${COLOURS.cars}">cars (${e.car0}) (${e.car1})</span>, ` +
    `<span style="color:${COLOURS.cones}">cones (${e.cone0}) (${e.cone1})</span>` +
    (st.reasked ? " — asked again after Undo" : "");
  $("proposal-env").dataset.env = JSON.stringify(e);
  $("files").textContent = `Accepted answers go to ${st.history}; each round is kept in ${st.rounds}.`;
  weights = Object.assign({}, st.start);
  buildSliders();
  $("accept").disabled = false;
  $("undo").disabled = !st.can_undo;
  $("why-samples").textContent = "planning the posterior samples…";
  t = 0;
  document.body.dataset.phase = "waiting";
  requestPlan();
  loadWhy(st.round);
}

// --------------------------------------------------------------------------- sliders

function buildSliders() {
  const form = $("weights");
  form.textContent = "";
  const [lo, hi] = open.range;
  for (const n of open.names) {
    const useful = (open.sliders || {})[n] || {lo, hi, changes: true};
    const row = document.createElement("div");
    row.className = "w";
    const label = document.createElement("label");
    label.textContent = n; label.htmlFor = `w-${n}`;
    const slider = document.createElement("input");
    slider.type = "range"; slider.id = `w-${n}`; slider.name = n;
    // log scale over where the plan changes; a typed value outside it widens it
    slider.min = Math.log(Math.min(useful.lo, weights[n] > 0 ? weights[n] : useful.lo));
    slider.max = Math.log(Math.max(useful.hi, weights[n] > 0 ? weights[n] : useful.hi));
    slider.step = "0.01";
    slider.dataset.changes = useful.changes ? "1" : "0";
    row.title = useful.changes
      ? `${FEATURE_HINTS[n] || n}. The slider spans ${fmt(useful.lo)} to ${fmt(useful.hi)}, where the plan here changes; ` +
        `the prior allows ${fmt(lo)} to ${fmt(hi)}.`
      : `${FEATURE_HINTS[n] || n}. Over the prior's whole range this weight does not change the plan here ` +
        "(the other weights as the round began).";
    if (!useful.changes) row.classList.add("flat");
    const num = document.createElement("input");
    num.type = "number"; num.id = `n-${n}`; num.step = "any"; num.name = n;
    if (n === open.unit) {
      slider.disabled = num.disabled = true; slider.dataset.fixed = num.dataset.fixed = "1";
      row.classList.add("fixed"); label.textContent = `${n} (unit)`;
    }
    slider.addEventListener("input", () => {
      weights[n] = +Math.min(hi, Math.max(lo, Math.exp(+slider.value))).toPrecision(6);
      num.value = fmt(weights[n]); syncButtons(); requestPlan();
    });
    num.addEventListener("change", () => {
      const v = Number(num.value);
      weights[n] = num.value.trim() === "" ? NaN : v;
      if (isFinite(v) && v > 0) {
        if (Math.log(v) < +slider.min) slider.min = Math.log(v);
        if (Math.log(v) > +slider.max) slider.max = Math.log(v);
        slider.value = Math.log(v);
      }
      syncButtons(); requestPlan();
    });
    row.append(label, slider, num);
    form.append(row);
  }
  setSliders();
}

function setSliders() {
  for (const n of open.names) {
    const w = weights[n];
    $(`n-${n}`).value = fmt(w);
    const slider = $(`w-${n}`);
    if (w > 0) {
      if (Math.log(w) < +slider.min) slider.min = Math.log(w);
      if (Math.log(w) > +slider.max) slider.max = Math.log(w);
      slider.value = Math.log(w);
    }
  }
}

// --------------------------------------------------------------------------- planning

function requestPlan() {
  if (inflight) { pending = true; return; }
  inflight = true; pending = false;
  const round = open.round, t0 = performance.now();
  // a number field left empty or invalid is sent as null: the server says what is wrong
  api("/api/plan", {round, token: open.token, weights})
    .then((p) => {
      if (!open || p.round !== open.round) return;
      plan = p;
      const ms = performance.now() - t0;
      const el = $("plan");
      el.dataset.hash = p.hash; el.dataset.reward = p.reward; el.dataset.ms = ms.toFixed(0);
      el.dataset.weights = JSON.stringify(p.weights);  // the weights this plan is for
      const here = p.plans[p.plans.length - 1];
      $("plan-summary").textContent = `reward under your weights: ${fmt(here.reward)} here` +
        (p.plans.length > 1 ? `, ${fmt(p.reward)} over all ${p.plans.length} environments` : "") +
        ` · ${here.violations.length} violation(s) here · replanned in ${ms.toFixed(0)} ms`;
      showTerms(here.terms);
      showViolations(here.violations);
      drawPrevious();
      if ($("message").dataset.kind === "error") say("");
    })
    .catch((e) => { say(e.message, "error"); if (e.status === 409) refresh(); })
    .finally(() => { inflight = false; if (pending) requestPlan(); });
}

function showTerms(terms) {
  const body = document.querySelector("#terms tbody");
  body.textContent = "";
  for (const n of world.features) {
    const t = terms[n];
    if (!t) continue;
    const tr = document.createElement("tr");
    tr.dataset.feature = n; tr.dataset.value = t.value; tr.dataset.share = t.share;
    tr.className = t.value > 0 ? "plus" : t.value < 0 ? "minus" : "zero";
    tr.title = FEATURE_HINTS[n] || n;
    const sign = t.value > 0 ? "+" : t.value < 0 ? "\u2212" : "";
    const cells = [n, sign + fmt(Math.abs(t.value)), `${(100 * t.share).toFixed(t.share > 0 && t.share < 0.01 ? 1 : 0)}%`];
    ["name", "value", "share"].forEach((k, i) => {
      const td = document.createElement("td"); td.className = k; td.textContent = cells[i]; tr.append(td);
    });
    const bar = document.createElement("td"); bar.className = "bar";
    const span = document.createElement("span"); span.style.width = `${(100 * t.share).toFixed(1)}%`;
    bar.append(span); tr.append(bar);
    body.append(tr);
  }
}

function showViolations(vs) {
  const ul = $("violations");
  ul.textContent = "";
  if (!vs.length) { const li = document.createElement("li"); li.className = "none"; li.textContent = "none"; ul.append(li); return; }
  for (const v of vs) {
    const li = document.createElement("li");
    li.textContent = `${v.kind.replace("_", " ")} at step ${v.step} (t = ${(v.step * world.dt).toFixed(2)} s, x ${v.x.toFixed(2)}, y ${v.y.toFixed(2)})`;
    ul.append(li);
  }
}

async function loadWhy(round) {
  try {
    const w = await api(`/api/why?round=${round}&token=${encodeURIComponent(open.token)}`);
    if (!open || w.round !== open.round) return;
    why = w;
    const box = $("why-samples");
    box.textContent = "";
    w.samples.forEach((s, i) => {
      const card = document.createElement("div");
      card.className = "card";
      const c = document.createElement("canvas");
      c.width = 90; c.height = 200; c.className = "why"; c.dataset.colour = SAMPLE_COLOURS[i % SAMPLE_COLOURS.length];
      const names = Object.keys(s.weights).filter((n) => n !== open.unit);
      const text = document.createElement("div");
      text.innerHTML = `<b style="color:${SAMPLE_COLOURS[i % SAMPLE_COLOURS.length]}">${s.map ? "MAP sample" : "sample " + (i + 1)}</b><br>` +
        names.map((n) => `${n} ${fmt(s.weights[n])}`).join("<br>") +
        `<br>${s.violations.length} violation(s)`;
      const use = document.createElement("button");
      use.type = "button"; use.textContent = "use these weights"; use.className = "use"; use.disabled = busyNow;
      use.addEventListener("click", () => {
        for (const n of open.names) if (n in s.weights && n !== open.unit) weights[n] = +s.weights[n].toPrecision(6);
        setSliders(); syncButtons(); requestPlan();
      });
      card.append(c, text, use);
      box.append(card);
    });
  } catch (e) {
    if (e.status !== 409) $("why-samples").textContent = e.message;
  }
}

function drawPrevious() {
  const box = $("previous-envs");
  const n = plan ? plan.plans.length - 1 : 0;
  $("previous").hidden = n === 0;
  while (box.children.length > n) box.lastChild.remove();
  for (let i = 0; i < n; i++) {
    let card = box.children[i];
    if (!card) {
      card = document.createElement("div"); card.className = "card";
      const c = document.createElement("canvas"); c.width = 90; c.height = 200;
      card.append(c, document.createElement("div"));
      box.append(card);
    }
    const p = plan.plans[i];
    card.lastChild.textContent = `design ${i + 1}: reward ${fmt(p.reward)}, ${p.violations.length} violation(s)`;
  }
}

// --------------------------------------------------------------------------- drawing

function view(canvas, env) {
  // fixed for an environment: from the road, where its cars and cones are and where they (and
  // the ego car at top speed) can get to in the plan's time, never from a plan, so moving a
  // slider never rescales the picture
  const xs = [world.fences[0] - 0.08, world.fences[1] + 0.08];
  const reach = world.steps * world.dt;
  let yhi = Math.max(2.4, reach * world.max_speed + 0.25), ylo = -0.35;
  for (const k of ["car0", "car1"]) yhi = Math.max(yhi, Math.min(env[k][1] + reach * world.car_speed, 3.0) + 0.2);
  for (const k of ["cone0", "cone1"]) yhi = Math.max(yhi, env[k][1] + 0.2);
  for (const k of ["car0", "car1", "cone0", "cone1"]) ylo = Math.max(-1.0, Math.min(ylo, env[k][1] - 0.15));
  const s = Math.min(canvas.width / (xs[1] - xs[0]), canvas.height / (yhi - ylo));
  const cx = canvas.width / 2 - s * (xs[0] + xs[1]) / 2;
  return {s, X: (x) => cx + s * x, Y: (y) => canvas.height - s * (y - ylo), ylo, yhi};
}

function timeColour(f) {  // blue at the start of the plan, amber at its end
  const a = [21, 101, 192], b = [249, 168, 37];
  return `rgb(${a.map((v, i) => Math.round(v + (b[i] - v) * f)).join(",")})`;
}

function car(ctx, v, x, y, heading, fill) {
  ctx.save();
  ctx.translate(v.X(x), v.Y(y));
  ctx.rotate(-(heading - Math.PI / 2));
  ctx.fillStyle = fill;
  const w = v.s * world.car_width, l = v.s * world.car_length;
  ctx.fillRect(-w / 2, -l / 2, w, l);
  ctx.strokeStyle = "rgba(0,0,0,0.55)"; ctx.lineWidth = 1;
  ctx.strokeRect(-w / 2, -l / 2, w, l);
  ctx.restore();
}

function lerp(a, b, f) { return a + (b - a) * f; }

function at(rows, time) {  // state rows (T+1, k) at a time in steps, linearly interpolated
  const k = Math.min(Math.floor(time), rows.length - 1), f = Math.min(time - k, 1);
  const r0 = rows[k], r1 = rows[Math.min(k + 1, rows.length - 1)];
  return r0.map((v, i) => lerp(v, r1[i], f));
}

function road(ctx, v, canvas) {
  const W = world.lane_width;
  ctx.fillStyle = COLOURS.offroad;  // off-road: everything past the fences
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.fillStyle = COLOURS.road;
  ctx.fillRect(v.X(world.fences[0]), 0, v.s * (world.fences[1] - world.fences[0]), canvas.height);
  ctx.fillStyle = COLOURS.goal;
  ctx.fillRect(v.X(world.goal_lane - W / 2), 0, v.s * W, canvas.height);
  ctx.fillStyle = COLOURS.wrong;
  ctx.fillRect(v.X(world.wrong_lane - W / 2), 0, v.s * W, canvas.height);
  ctx.strokeStyle = "#111"; ctx.lineWidth = 2;
  for (const xf of world.fences) { ctx.beginPath(); ctx.moveTo(v.X(xf), 0); ctx.lineTo(v.X(xf), canvas.height); ctx.stroke(); }
  ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.5; ctx.setLineDash([8, 8]);
  for (const xl of [-W / 2, W / 2]) {
    ctx.beginPath(); ctx.moveTo(v.X(xl), 0); ctx.lineTo(v.X(xl), canvas.height); ctx.stroke();
  }
  ctx.setLineDash([]);
}

// draw an environment and one plan entry (ego states, the other cars' positions, violations) at
// a time; opts.colour draws the plan in one colour (a posterior sample) instead of by time
function drawScene(canvas, env, entry, time, opts = {}) {
  const ctx = canvas.getContext("2d");
  const v = view(canvas, env);
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  road(ctx, v, canvas);
  for (const k of ["cone0", "cone1"]) {  // cones: orange triangles
    const [x, y] = env[k], r = Math.max(3, v.s * 0.03);
    ctx.fillStyle = COLOURS.cones;
    ctx.beginPath(); ctx.moveTo(v.X(x), v.Y(y) - r); ctx.lineTo(v.X(x) - r, v.Y(y) + r); ctx.lineTo(v.X(x) + r, v.Y(y) + r); ctx.fill();
  }
  const steps = entry ? entry.ego.length - 1 : world.steps;
  const tt = Math.min(time, steps);
  // the other cars, moving in step with the plan, with a faint trace of where they go
  for (let c = 0; c < 2; c++) {
    const [x0, y0] = env[`car${c}`];
    ctx.globalAlpha = 0.1;
    for (let s = 0; s <= steps; s++) car(ctx, v, x0, y0 + s * world.dt * world.car_speed, Math.PI / 2, COLOURS.cars);
    ctx.globalAlpha = 1;
    const now = entry ? at(entry.cars, tt) : [x0, y0, x0, y0];
    car(ctx, v, now[2 * c], entry ? now[2 * c + 1] : y0, Math.PI / 2, COLOURS.cars);
  }
  if (entry) {
    trail(ctx, v, entry.ego, opts.colour || null, tt, !opts.colour);
    for (const vi of entry.violations) {  // violations: a black ring and cross where and when they happen
      const hit = vi.step <= tt + 1e-6, r = Math.max(4, v.s * 0.045);
      ctx.strokeStyle = COLOURS.violations; ctx.globalAlpha = hit ? 1 : 0.35; ctx.lineWidth = hit ? 2 : 1.2;
      ctx.beginPath(); ctx.arc(v.X(vi.x), v.Y(vi.y), r, 0, 2 * Math.PI); ctx.stroke();
      ctx.beginPath(); ctx.moveTo(v.X(vi.x) - r * 0.6, v.Y(vi.y) - r * 0.6); ctx.lineTo(v.X(vi.x) + r * 0.6, v.Y(vi.y) + r * 0.6);
      ctx.moveTo(v.X(vi.x) + r * 0.6, v.Y(vi.y) - r * 0.6); ctx.lineTo(v.X(vi.x) - r * 0.6, v.Y(vi.y) + r * 0.6); ctx.stroke();
      ctx.globalAlpha = 1;
    }
    const s = at(entry.ego, tt);
    car(ctx, v, s[0], s[1], s[2], opts.colour || COLOURS.ego);
  } else {
    car(ctx, v, 0, 0, Math.PI / 2, COLOURS.ego);
  }
}

function trail(ctx, v, ego, colour, tt, timeColoured) {
  ctx.lineWidth = timeColoured ? 2.5 : 2;
  for (let k = 0; k + 1 < ego.length; k++) {
    const f = k / Math.max(1, ego.length - 2);
    ctx.strokeStyle = colour || timeColour(f);
    ctx.globalAlpha = k < tt ? 1 : 0.3;
    ctx.beginPath(); ctx.moveTo(v.X(ego[k][0]), v.Y(ego[k][1])); ctx.lineTo(v.X(ego[k + 1][0]), v.Y(ego[k + 1][1])); ctx.stroke();
  }
  ctx.globalAlpha = 1;
  for (let k = 0; k < ego.length; k++) {
    ctx.fillStyle = colour || timeColour(k / Math.max(1, ego.length - 1));
    ctx.beginPath(); ctx.arc(v.X(ego[k][0]), v.Y(ego[k][1]), timeColoured ? 2.5 : 1.8, 0, 2 * Math.PI); ctx.fill();
  }
}

function legend() {  // the legend's swatches in the colours the drawing uses
  const paint = {ego: COLOURS.ego, cars: COLOURS.cars, goal: COLOURS.goal, wrong: COLOURS.wrong, offroad: COLOURS.offroad};
  for (const [k, c] of Object.entries(paint)) document.querySelector(`#legend .sw.${k}`).style.backgroundColor = c;
  document.querySelector("#legend .sw.cones").style.borderBottomColor = COLOURS.cones;
  document.querySelector("#legend .sw.violations").style.borderColor = COLOURS.violations;
  document.querySelector("#legend .sw.ego").style.backgroundImage =
    `linear-gradient(90deg, ${timeColour(0)} 0 30%, ${COLOURS.ego} 30% 70%, ${timeColour(1)} 70%)`;
}

function frame(now) {
  const steps = plan ? plan.plans[0].ego.length - 1 : world.steps;
  if (lastFrame !== null && playing) {
    t += (now - lastFrame) / 1000 / world.dt;
    if (t > steps + HOLD / world.dt) t = 0;
  }
  lastFrame = now;
  const tt = Math.min(t, steps);
  $("time").value = Math.round(1000 * tt / steps);
  $("clock").textContent = `t = ${(tt * world.dt).toFixed(2)} s`;
  if (open) {
    const here = plan ? plan.plans[plan.plans.length - 1] : null;
    drawScene($("main"), open.env, here, tt);
    if (why) document.querySelectorAll("canvas.why").forEach((c, i) => {
      if (why.samples[i]) drawScene(c, open.env, why.samples[i], tt, {colour: c.dataset.colour});
    });
    if (plan) document.querySelectorAll("#previous-envs canvas").forEach((c, i) => {
      const p = plan.plans[i];
      if (p) drawScene(c, p.env, p, tt);
    });
  }
  requestAnimationFrame(frame);
}

// --------------------------------------------------------------------------- answers

async function accept() {
  if (!open) return;
  const round = open.round;
  busy(true, "sending your answer");
  try {
    const r = await api("/api/accept", {round, token: open.token, weights});
    say(`Accepted: design ${r.designs} appended to the history file.`, "info");
  } catch (e) {
    say(e.message, "error");
  }
  refresh();
}

async function undo() {
  if (!open) return;
  busy(true, "undoing");
  try {
    const r = await api("/api/undo", {round: open.round, token: open.token});
    say(`Undone: design ${r.undone} removed from the history file; that environment is asked again.`, "info");
  } catch (e) {
    say(e.message, "error");
  }
  refresh();
}

async function main() {
  world = await api("/api/world");
  legend();
  $("accept").addEventListener("click", accept);
  $("undo").addEventListener("click", undo);
  $("play").addEventListener("click", () => { playing = !playing; $("play").textContent = playing ? "Pause" : "Play"; });
  $("time").addEventListener("input", () => {
    playing = false; $("play").textContent = "Play";
    const steps = plan ? plan.plans[0].ego.length - 1 : 10;
    t = (+$("time").value / 1000) * steps;
  });
  // another tab may answer this round: look now and then, and when this tab comes back
  document.addEventListener("visibilitychange", () => { if (!document.hidden) refresh(); });
  setInterval(() => { if (document.body.dataset.phase === "waiting") refresh(); }, 5000);
  requestAnimationFrame(frame);
  refresh();
}

main().catch((e) => say(`the page failed to start: ${e.message}`, "error"));
