// pidpole's page: the HTTP API of this server, nothing else (no CDN, no build step).
import { capText, fmt, tickLabel, ticks } from "./format.js";

const $ = (id) => document.getElementById(id);
const KEY = "pidpole.api-key";

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  for (const c of children) node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return node;
}

// every answer that is not 2xx becomes an Error whose message a person can read
class ApiError extends Error {
  constructor(status, message, fields) {
    super(message);
    this.status = status;
    this.fields = fields; // [[loc, msg], ...] for a 422
  }
}

async function api(path, options = {}) {
  const headers = { ...(options.headers || {}) };
  const key = localStorage.getItem(KEY);
  if (key) headers.Authorization = `Bearer ${key}`;
  let response;
  try {
    response = await fetch(path, { ...options, headers });
  } catch (err) {
    throw new ApiError(0, "the service does not answer; is it running?");
  }
  const text = await response.text();
  let body = null;
  try { body = text ? JSON.parse(text) : null; } catch { body = text; }
  if (response.ok) return body;
  const detail = body && body.detail !== undefined ? body.detail : text;
  const retry = response.headers.get("Retry-After");
  const again = retry ? ` (try again in ${retry} s)` : "";
  if (response.status === 401) {
    throw new ApiError(401, "this service needs an API key: enter it under “API key” above");
  }
  if (Array.isArray(detail)) {
    const fields = detail.map((d) => [d.loc || [], d.msg || String(d)]);
    const message = fields.map(([loc, msg]) => `${loc.filter((p) => p !== "body").join(".") || "request"}: ${msg}`).join("\n");
    throw new ApiError(response.status, message, fields);
  }
  throw new ApiError(response.status, `${detail}${again}`);
}

// a plain link cannot send the API key: with a key, links to the API fetch with it and hand
// the browser the answer (a download for CSV, a new tab otherwise)
async function openWithKey(event) {
  const link = event.currentTarget;
  if (!localStorage.getItem(KEY)) return; // no key: the plain link works
  event.preventDefault();
  const headers = { Authorization: `Bearer ${localStorage.getItem(KEY)}` };
  const response = await fetch(link.href, { headers });
  const url = URL.createObjectURL(await response.blob());
  if (link.dataset.download) {
    const a = el("a", { href: url, download: link.dataset.download });
    document.body.append(a);
    a.click();
    a.remove();
  } else {
    window.open(url, "_blank");
  }
}

function keyedLink(link) {
  link.addEventListener("click", (e) => openWithKey(e).catch((err) => show("job-error", err)));
  return link;
}

function show(id, err) {
  $(id).textContent = err ? (err.message || String(err)) : "";
}

// --- the start page -----------------------------------------------------------------------

let bench = {};

async function loadPlants() {
  const plants = await api("/v1/plants");
  for (const p of plants) {
    bench[p.name] = p;
    $("bench").append(el("option", { value: p.name }, `${p.name}: ${p.label}`));
  }
}

function pickBench() {
  const p = bench[$("bench").value];
  for (const k of ["K", "L", "T", "zeta"]) $(k).value = p ? p[k] : "";
  if (p) $("box_scale").value = "absolute"; // the paper's convention for its bench
}

function plantOfForm() {
  const name = $("bench").value;
  const values = Object.fromEntries(["K", "L", "T", "zeta"].map((k) => [k, $(k).value.trim()]));
  const p = bench[name];
  if (p && ["K", "L", "T", "zeta"].every((k) => Number(values[k]) === p[k])) return { name };
  const plant = {};
  for (const [k, v] of Object.entries(values)) plant[k] = v === "" ? null : Number(v);
  const label = $("plant-name").value.trim();
  if (label) plant.name = label; // the user's name for a plant given by its parameters
  // the identified model, unchanged: its data's interval floors the delay
  if (identified && ["K", "L", "T", "zeta"].every((k) => plant[k] === identified.plant[k])) {
    plant.sample_interval = identified.sample_interval;
    if (identified.foptd) plant.foptd = identified.foptd; // an FOPTD fit's own first-order model
  }
  return plant;
}

function checked(name) {
  return [...document.querySelectorAll(`input[name=${name}]:checked`)].map((c) => c.value);
}

async function submitDesign(event) {
  event.preventDefault();
  show("plant-error"); show("design-error");
  const body = {
    plant: plantOfForm(),
    samples: Number($("samples").value),
    seed: Number($("seed").value),
    preset: $("preset").value,
    box_scale: $("box_scale").value,
    pole_types: checked("pole"),
    kp_from: checked("kp"),
  };
  if ($("max_ms").value.trim() !== "") body.max_ms = Number($("max_ms").value);
  $("submit").disabled = true;
  try {
    const job = await api("/v1/jobs", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify(body),
    });
    location.assign(`/ui/jobs/${job.id}`);
  } catch (err) {
    // the message goes beside what it concerns: the plant, or the design's options
    const plantFields = (err.fields || []).filter(([loc]) => loc.includes("plant"));
    if (plantFields.length) show("plant-error", { message: plantFields.map(([l, m]) => `${l.slice(2).join(".") || "plant"}: ${m}`).join("\n") });
    const other = (err.fields || []).filter(([loc]) => !loc.includes("plant"));
    if (!err.fields || other.length) show("design-error", err.fields ? { message: other.map(([l, m]) => `${l.filter((p) => p !== "body").join(".")}: ${m}`).join("\n") } : err);
  } finally {
    $("submit").disabled = false;
  }
}

function linePlot(title, xs, series, xlabel, ylabel) {
  const W = 640, H = 260, m = { l: 55, r: 10, t: 24, b: 36 };
  const all = series.flatMap((s) => s.y.filter(Number.isFinite));
  const [x0, x1] = [Math.min(...xs), Math.max(...xs)];
  let [y0, y1] = [Math.min(...all), Math.max(...all)];
  if (y0 === y1) { y0 -= 1; y1 += 1; }
  const sx = (x) => m.l + ((x - x0) / (x1 - x0 || 1)) * (W - m.l - m.r);
  const sy = (y) => H - m.b - ((y - y0) / (y1 - y0)) * (H - m.t - m.b);
  const svg = svgEl("svg", { viewBox: `0 0 ${W} ${H}`, role: "img", "aria-label": title });
  svg.append(svgEl("text", { x: W / 2, y: 16, "text-anchor": "middle", "font-size": 13 }, title));
  axes(svg, W, H, m, x0, x1, y0, y1, xlabel, ylabel);
  series.forEach((s, i) => {
    const d = xs.map((x, k) => `${k ? "L" : "M"}${sx(x).toFixed(1)},${sy(s.y[k]).toFixed(1)}`).join("");
    svg.append(svgEl("path", { d, fill: "none", stroke: s.color, "stroke-width": 1.6 }));
    svg.append(svgEl("text", { x: W - m.r - 4, y: m.t + 14 + 15 * i, "text-anchor": "end", fill: s.color, "font-size": 12 }, s.label));
  });
  return svg;
}

// the identified model's data interval: a job designs for at least half of it as the delay
let identified = null;

async function identifyCsv() {
  show("identify-error");
  $("identify-result").replaceChildren();
  const text = $("csv").value;
  const cols = [$("col-t").value, $("col-u").value, $("col-y").value];
  const q = new URLSearchParams({ time: cols[0], input: cols[1], output: cols[2], curves: "true" });
  if ($("initial-input").value.trim() !== "") q.set("initial_input", $("initial-input").value.trim());
  try {
    const doc = await api(`/v1/identify?${q}`, { method: "POST", headers: { "Content-Type": "text/csv" }, body: text });
    const p = doc.plant, se = doc.stderr, ci = doc.ci95;
    $("bench").value = "";
    for (const k of ["K", "L", "T", "zeta"]) $(k).value = p[k];
    identified = { plant: p, sample_interval: doc.sample_interval, structure: doc.structure, ci95: ci, foptd: doc.foptd };
    $("box_scale").value = "plant"; // an identified plant is sampled at its own time scale
    const names = { dc_gain: "dc gain", L: "delay L", tau1: "lag tau1", tau2: "lag tau2", T: "T", zeta: "ζ" };
    const rows = Object.entries(doc.parameters).map(([k, v]) =>
      el("tr", {}, el("td", {}, names[k] || k), el("td", {}, fmt(v)),
        el("td", {}, se[k] === null ? "–" : `± ${fmt(se[k], 2)}`),
        el("td", {}, `[${fmt(ci[k][0], 3)}, ${ci[k][1] === null ? "∞" : fmt(ci[k][1], 3)}]`)));
    const table = el("table", {}, el("thead", {}, el("tr", {}, el("th", {}, "parameter"), el("th", {}, "value"),
      el("th", {}, "std. error"), el("th", {}, "95 % interval"))), el("tbody", {}, ...rows));
    const bounded = Object.values(ci).every(([lo, hi]) => lo !== null && hi !== null);
    const certifyBox = el("p", { class: "certify-options" },
      el("label", { for: "certify-max-ms" }, "max Ms (optional) "),
      el("input", { id: "certify-max-ms", type: "number", step: "any", min: "1" }), " ",
      el("button", { type: "button", id: "certify-ci95" }, "Certify over the 95 % intervals"),
      el("span", { class: "muted" }, bounded
        ? " a controller proven stable, with the true delay, for every plant the intervals allow"
        : " (an interval is unbounded: give the region to pidpole certify instead)"));
    if (!bounded) certifyBox.querySelector("button").disabled = true;
    certifyBox.querySelector("button").addEventListener("click", certifyIdentified);
    $("identify-result").append(
      el("p", {}, `fitted ${doc.structure} model (least BIC of ${doc.candidates.length}), NRMSE ${fmt(doc.fit.nrmse, 3)} %, R² ${fmt(doc.fit.r2, 4)} (${doc.n} samples every ${fmt(doc.sample_interval, 3)} s); the plant fields above are filled in`),
      table,
      ...doc.warnings.map((w) => el("p", { class: "warning" }, `warning: ${w}`)),
      certifyBox,
      el("p", { class: "error", id: "certify-error", role: "alert" }));
    const c = doc.curves;
    $("identify-result").append(linePlot("step test: data and fitted model", c.t,
      [{ y: c.y, label: `data (${cols[2]})`, color: "#5b6475" }, { y: c.fitted, label: "fitted model", color: "#d1242f" }],
      `${cols[0]} (s)`, cols[2]));
  } catch (err) {
    show("identify-error", err);
  }
}

// a certification over the identified model's 95 % intervals: a job of its own page
async function certifyIdentified() {
  show("certify-error");
  const plant = { ...identified.plant, sample_interval: identified.sample_interval };
  if (identified.foptd) plant.foptd = identified.foptd;
  const label = $("plant-name").value.trim();
  plant.name = label || null;
  const body = { plant, region: "ci95", intervals: { structure: identified.structure, ci95: identified.ci95 } };
  if ($("certify-max-ms").value.trim() !== "") body.max_ms = Number($("certify-max-ms").value);
  $("certify-ci95").disabled = true;
  try {
    const run = await api("/v1/certifications", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify(body),
    });
    location.assign(`/ui/certifications/${run.id}`);
  } catch (err) {
    show("certify-error", err);
    $("certify-ci95").disabled = false;
  }
}

async function loadLists() {
  try {
    const jobs = await api("/v1/jobs?limit=20&standalone=true");
    const body = $("jobs").tBodies[0];
    body.replaceChildren(...jobs.items.map((j) => el("tr", {},
      el("td", {}, el("a", { href: `/ui/jobs/${j.id}` }, j.id.slice(0, 8))),
      el("td", {}, j.request.plant.name || `K ${fmt(j.request.plant.K)}, L ${fmt(j.request.plant.L)}`),
      el("td", {}, j.request.samples), el("td", {}, j.status),
      el("td", {}, `${j.progress.done}/${j.progress.total}`),
      el("td", {}, new Date(j.created_at).toLocaleString()))));
    const studies = await api("/v1/studies?limit=20");
    $("studies").tBodies[0].replaceChildren(...studies.items.map((s) => el("tr", {},
      el("td", {}, el("a", { href: `/ui/studies/${s.id}` }, s.id.slice(0, 8))), el("td", {}, s.status), el("td", {}, `${s.progress.done}/${s.progress.total}`),
      el("td", {}, s.status === "succeeded" && s.request.report !== false ? keyedLink(el("a", { href: `/v1/studies/${s.id}/report` }, "report")) : "–"))));
    const fleets = await api("/v1/fleets?limit=20");
    $("fleets").tBodies[0].replaceChildren(...fleets.items.map((f) => el("tr", {},
      el("td", {}, el("a", { href: `/ui/fleets/${f.id}` }, f.id.slice(0, 8))), el("td", {}, f.status),
      el("td", {}, `${f.progress.done}/${f.progress.total} loops`), el("td", {}, new Date(f.created_at).toLocaleString()))));
    const certs = await api("/v1/certifications?limit=20");
    $("certifications").tBodies[0].replaceChildren(...certs.items.map((r) => el("tr", {},
      el("td", {}, el("a", { href: `/ui/certifications/${r.id}` }, r.id.slice(0, 8))),
      el("td", {}, r.request.plant.name || `K ${fmt(r.request.plant.K)}, L ${fmt(r.request.plant.L)}`),
      el("td", {}, r.status), el("td", {}, new Date(r.created_at).toLocaleString()))));
  } catch (err) {
    show("jobs-error", err);
  }
}

// a whole plant's loops: a long CSV read in the browser and sent as it is
async function submitFleet() {
  show("fleet-error");
  const file = $("fleet-file").files[0];
  if (!file) { show("fleet-error", { message: "choose the long CSV first" }); return; }
  const q = new URLSearchParams({ loop: $("fleet-loop").value, time: $("fleet-t").value, input: $("fleet-u").value,
    output: $("fleet-y").value, samples: $("fleet-samples").value });
  $("fleet-submit").disabled = true;
  try {
    const run = await api(`/v1/fleets?${q}`, { method: "POST", headers: { "Content-Type": "text/csv" }, body: await file.text() });
    location.assign(`/ui/fleets/${run.id}`);
  } catch (err) {
    show("fleet-error", err);
    $("fleet-submit").disabled = false;
  }
}

// --- a job's page -------------------------------------------------------------------------

function svgEl(tag, attrs = {}, text) {
  const node = document.createElementNS("http://www.w3.org/2000/svg", tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== undefined) node.textContent = text;
  return node;
}

// about n round tick values within [lo, hi] (steps of 1, 2 or 5 times a power of ten)
function axes(svg, W, H, m, x0, x1, y0, y1, xlabel, ylabel) {
  svg.append(svgEl("rect", { x: m.l, y: m.t, width: W - m.l - m.r, height: H - m.t - m.b, fill: "none", stroke: "#c3c9d5" }));
  svg.append(svgEl("text", { x: (W + m.l) / 2, y: H - 6, "text-anchor": "middle", "font-size": 12 }, xlabel));
  svg.append(svgEl("text", { x: 12, y: H / 2, transform: `rotate(-90 12 ${H / 2})`, "text-anchor": "middle", "font-size": 12 }, ylabel));
  const sx = (x) => m.l + ((x - x0) / (x1 - x0 || 1)) * (W - m.l - m.r);
  const sy = (y) => H - m.b - ((y - y0) / (y1 - y0 || 1)) * (H - m.t - m.b);
  const xt = ticks(x0, x1), yt = ticks(y0, y1);
  xt.forEach((v, i) => {
    const x = sx(v);
    // the last label ends at its tick so that it stays inside the figure
    const anchor = i === xt.length - 1 && x > W - m.r - 20 ? "end" : i === 0 && x < m.l + 20 ? "start" : "middle";
    svg.append(svgEl("line", { x1: x, x2: x, y1: H - m.b, y2: H - m.b + 4, stroke: "#5b6475" }));
    svg.append(svgEl("text", { x, y: H - m.b + 14, "text-anchor": anchor, "font-size": 10, class: "tick-x" }, tickLabel(v, xt.length > 1 ? xt[1] - xt[0] : Math.abs(v) || 1)));
  });
  for (const v of yt) {
    const y = sy(v);
    svg.append(svgEl("line", { x1: m.l - 4, x2: m.l, y1: y, y2: y, stroke: "#5b6475" }));
    svg.append(svgEl("text", { x: m.l - 6, y: y + 3, "text-anchor": "end", "font-size": 10, class: "tick-y" }, tickLabel(v, yt.length > 1 ? yt[1] - yt[0] : Math.abs(v) || 1)));
  }
}

function scatter(points, a, b, names, centre) {
  const W = 320, H = 280, m = { l: 48, r: 8, t: 10, b: 34 };
  const xs = points.map((p) => p[a]), ys = points.map((p) => p[b]);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const sx = (x) => m.l + ((x - x0) / (x1 - x0 || 1)) * (W - m.l - m.r);
  const sy = (y) => H - m.b - ((y - y0) / (y1 - y0 || 1)) * (H - m.t - m.b);
  const svg = svgEl("svg", { viewBox: `0 0 ${W} ${H}`, role: "img", "aria-label": `stable gains, ${names[b]} against ${names[a]}` });
  axes(svg, W, H, m, x0, x1, y0, y1, names[a], names[b]);
  const dots = svgEl("g", { fill: "#1f6feb", "fill-opacity": 0.35 });
  for (let k = 0; k < xs.length; k++) dots.append(svgEl("circle", { cx: sx(xs[k]).toFixed(1), cy: sy(ys[k]).toFixed(1), r: 1.4 }));
  svg.append(dots);
  if (centre) {
    svg.append(svgEl("text", { x: sx(centre[a]), y: sy(centre[b]) + 5, "text-anchor": "middle", "font-size": 16, fill: "#d1242f" }, "★"));
  }
  return svg;
}

async function drawRegion(jobId, doc) {
  const pt = $("region-pole").value;
  const robust = doc.robust[pt];
  $("region").replaceChildren();
  if (!robust) { $("region").append(el("p", {}, `no stable sample for ${pt} poles`)); return; }
  const page = await api(`/v1/jobs/${jobId}/points?pole_type=${pt}&limit=3000`);
  // the gains' units follow Kp's (the plant's input per output unit): Ki per second, Kd seconds
  const units = { Kp: "Kp (input per output unit)", Ki: "Ki (Kp units / s)", Kd: "Kd (Kp units · s)" };
  const names = page.columns.map((c) => units[c] || c);
  const centre = [null, null, null, robust.Kp, robust.Ki, robust.Kd];
  for (const [a, b] of [[3, 4], [3, 5], [4, 5]]) $("region").append(scatter(page.items, a, b, names, centre));
  const target = targetText(doc);
  const what = target ? `samples kept by ${target}` : "stable samples";
  $("region").append(el("p", { id: "region-caption" }, `${page.items.length} of ${page.total} ${what}; ★ the robust controller (${sourceText(robust)})`));
}

const COLORS = ["#1f6feb", "#d1242f", "#1a7f37", "#9a6700", "#8250df"];

async function drawResponses(jobId, doc) {
  const pt = $("region-pole").value;
  $("responses").replaceChildren();
  if (!doc.robust[pt]) return;
  const r = await api(`/v1/jobs/${jobId}/responses?pole_type=${pt}`);
  const names = Object.keys(r.controllers);
  const series = (key) => names.map((n, i) => ({ y: r.controllers[n][key], label: n, color: COLORS[i % COLORS.length] }));
  $("responses").append(
    linePlot("set-point step: process output", r.t, series("setpoint_y"), "time (s)", "output y"),
    linePlot("load step at the input: process output", r.t, series("disturbance_y"), "time (s)", "output y"));
}

// a standard-form PID a plant can run: Kc, Ti, Td > 0 (Td = 0 for a PI)
function positive(st) {
  return !!st && st.Kc > 0 && st.Ti > 0 && st.Td >= 0;
}

function renderRecommendation(doc) {
  const rec = doc.recommended || {};
  const box = $("recommended");
  if (!rec.controller) {
    box.replaceChildren(el("p", { class: "warning" }, rec.reason || "no recommendation in this result"));
    return;
  }
  const g = rec.gains, st = rec.standard || {};
  box.replaceChildren(
    el("p", { id: "recommended-controller", class: "recommended" },
      el("strong", {}, rec.controller), `: Kp ${fmt(g.Kp)}, Ki ${fmt(g.Ki)}, Kd ${fmt(g.Kd)} `,
      `(Kc ${fmt(st.Kc)}, Ti ${fmt(st.Ti)}, Td ${fmt(st.Td)}); Ms ${fmt(rec.Ms, 3)}, Pm ${fmt(rec.Pm, 3)}°, load IAE ${fmt(rec.IAE_ld, 4)}`),
    el("p", {}, rec.reason),
    ...(rec.flagged || []).map((f) => el("p", { class: "muted" }, `${f.controller} left out: ${f.why}`)));
}

function exportLink(doc, pt, format, label) {
  const link = el("a", { href: "#", class: "export", "data-format": format, "data-pole": pt }, label);
  link.addEventListener("click", (e) => {
    e.preventDefault();
    downloadCode(doc, pt, format).catch((err) => show("export-error", err));
  });
  return link;
}

// the robust controller of a pole type as code (POST /v1/export), saved as a file
async function downloadCode(doc, pt, format) {
  show("export-error");
  const r = doc.robust[pt];
  const body = { gains: { Kp: r.Kp, Ki: r.Ki, Kd: r.Kd }, ts: Number($("export-ts").value), format,
    plant: doc.plant.name || `K ${doc.plant.K}, L ${doc.plant.L}, T ${doc.plant.T}, zeta ${doc.plant.zeta}` };
  const n = Number($("export-n").value);
  if (n > 0) body.filter_n = n;
  body.discretization = $("export-method").value;
  body.anti_windup = $("export-aw").value;
  const lo = $("export-lo").value.trim(), hi = $("export-hi").value.trim();
  if (lo !== "" || hi !== "") body.u_limits = [lo === "" ? -1e300 : Number(lo), hi === "" ? 1e300 : Number(hi)];
  const codeName = $("export-name").value.trim() || "pidpole_pid";
  body.name = codeName;
  const headers = { "Content-Type": "application/json" };
  const key = localStorage.getItem(KEY);
  if (key) headers.Authorization = `Bearer ${key}`;
  const response = await fetch("/v1/export", { method: "POST", headers, body: JSON.stringify(body) });
  const text = await response.text();
  if (!response.ok) {
    let detail = text;
    try { const d = JSON.parse(text).detail; detail = Array.isArray(d) ? d.map((x) => `${x.loc.slice(1).join(".")}: ${x.msg}`).join("\n") : d; } catch { /* not JSON */ }
    throw new ApiError(response.status, detail);
  }
  const name = `${codeName}${{ c: ".h", st: ".st", python: ".py" }[format]}`;
  const link = el("a", { href: URL.createObjectURL(new Blob([text], { type: "text/plain" })), download: name });
  document.body.append(link);
  link.click();
  link.remove();
  document.body.dataset.exported = format; // tests read what was made
  window.lastExport = text;
}

const CSV_CAP = 100000; // the points route's largest page

// the CSV of the chosen pole type's stable points, and what the link leaves out
function csvLink(jobId, doc, pt) {
  $("link-csv").href = `/v1/jobs/${jobId}/points?format=csv&pole_type=${pt}&limit=${CSV_CAP}`;
  $("csv-cap").textContent = capText(pt, doc.robust[pt] ? doc.robust[pt].n_stable : 0, CSV_CAP);
}

// "Ms ≤ 1.6 and Pm ≥ 40°" for a design to a robustness target, "" without one
function targetText(doc) {
  const parts = [];
  if (doc.max_ms !== null && doc.max_ms !== undefined) parts.push(`Ms ≤ ${fmt(doc.max_ms, 4)}`);
  if (doc.min_pm !== null && doc.min_pm !== undefined) parts.push(`Pm ≥ ${fmt(doc.min_pm, 4)}°`);
  return parts.join(" and ");
}

function sourceText(r) {
  return r.robust_source === "nearest_kept_point" ? "kept point nearest the centroid" : "centroid";
}

function renderResult(jobId, doc) {
  $("job-result").hidden = false;
  $("link-json").href = `/v1/jobs/${jobId}/result`;
  csvLink(jobId, doc, doc.pole_types.includes("real") ? "real" : doc.pole_types[0]);
  $("link-csv").dataset.download = `pidpole-${jobId.slice(0, 8)}-points.csv`;
  keyedLink($("link-json"));
  keyedLink($("link-csv"));
  // what was designed differently from the request (a delay below half the data's interval)
  $("result-notes").replaceChildren(...(doc.notes || []).map((n) => el("p", { class: "warning" }, `note: ${n}`)));
  renderRecommendation(doc);
  // with a target the table holds the kept samples' centroids (or the kept point nearest one)
  const target = targetText(doc);
  $("robust-heading").textContent = target
    ? `Robust controllers (centroid of the samples kept by ${target} with the true delay, or the kept point nearest it)`
    : "Robust controllers (centroid of the stable samples)";
  $("robust-count").textContent = target ? "kept samples" : "stable samples";
  const body = $("robust").tBodies[0];
  body.replaceChildren(...doc.pole_types.map((pt) => {
    const r = doc.robust[pt];
    if (!r) return el("tr", {}, el("td", {}, pt), el("td", { colspan: 15 }, target ? `no sample meets ${target}: a looser target, the published box or more samples` : "no stabilising sample: try the published box, more samples or wider ranges"));
    const m = r.measures || {}, ex = m.exact || {}, st = r.standard || {};
    return el("tr", {}, el("td", {}, pt), el("td", {}, doc.selected[pt]),
      ...[r.Kp, r.Ki, r.Kd, st.Kc, st.Ti, st.Td].map((v) => el("td", {}, fmt(v))),
      el("td", {}, r.n_stable), el("td", {}, sourceText(r)), el("td", {}, fmt(ex.Ms ?? m.Ms, 3)), el("td", {}, fmt(ex.Pm ?? m.Pm, 3)),
      el("td", {}, fmt(ex.Gm ?? m.Gm, 3)), el("td", {}, fmt(ex.stable)),
      el("td", positive(st) ? {} : { class: "warning" }, positive(st) ? "yes" : "no: negative Kc, Ti or Td"),
      el("td", {}, ...[["c", "C"], ["st", "ST"], ["python", "Python"]].flatMap(([f, label], i) => [
        i ? " · " : "", exportLink(doc, pt, f, label)])));
  }));
  if (!$("export-ts").value) $("export-ts").value = fmt(doc.plant.L / 10, 3); // a tenth of the delay
  $("classical").tBodies[0].replaceChildren(...Object.entries(doc.classical || {}).map(([name, c]) => {
    if (!c.gains) return el("tr", {}, el("td", {}, name), el("td", { colspan: 10 }, c.reason || "not applicable"));
    const g = c.gains, st = c.standard || {}, ex = (c.measures || {}).exact || {};
    return el("tr", {}, el("td", {}, name), ...[g.Kp, g.Ki, g.Kd, st.Kc, st.Ti, st.Td].map((v) => el("td", {}, fmt(v))),
      el("td", {}, fmt(ex.Ms, 3)), el("td", {}, fmt(ex.Pm, 3)), el("td", {}, fmt(ex.Gm, 3)), el("td", {}, fmt(c.measures.IAE_ld, 4)));
  }));
  const counts = $("counts");
  counts.tHead.replaceChildren(el("tr", {}, el("th", {}, "pole type"), ...doc.kp_from.map((k) => el("th", {}, k))));
  counts.tBodies[0].replaceChildren(...doc.pole_types.map((pt) =>
    el("tr", {}, el("td", {}, pt), ...doc.kp_from.map((k) => el("td", {}, doc.counts[pt][k])))));
  $("region-pole").replaceChildren(...doc.pole_types.map((pt) => el("option", { value: pt }, pt)));
  $("region-pole").value = doc.pole_types.includes("real") ? "real" : doc.pole_types[0];
  $("region-pole").onchange = () => {
    csvLink(jobId, doc, $("region-pole").value);
    drawRegion(jobId, doc).catch((err) => show("job-error", err));
    drawResponses(jobId, doc).catch((err) => show("job-error", err));
  };
  return Promise.all([drawRegion(jobId, doc), drawResponses(jobId, doc)]);
}

async function followJob(jobId) {
  $("job").hidden = false;
  $("job-title").textContent = `Job ${jobId.slice(0, 8)}`;
  $("cancel").onclick = async () => {
    try { await api(`/v1/jobs/${jobId}`, { method: "DELETE" }); } catch (err) { show("job-error", err); }
  };
  for (;;) {
    let job;
    try {
      job = await api(`/v1/jobs/${jobId}`);
    } catch (err) {
      show("job-error", err);
      return;
    }
    const plant = job.request.plant;
    // a bench plant by its name; any other by its parameters (an identified one says so)
    const params = `${plant.sample_interval ? "identified model" : "plant"} K ${fmt(plant.K)}, L ${fmt(plant.L)}, T ${fmt(plant.T)}, ζ ${fmt(plant.zeta)}`;
    const what = plant.K === undefined || plant.K === null ? plant.name : plant.name ? `${plant.name} (${params})` : params;
    $("job-title").textContent = `Job ${jobId.slice(0, 8)}: ${what}, ${job.request.samples} samples`;
    $("job-status").textContent = `${job.status}: ${job.progress.done} of ${job.progress.total} shards sampled`;
    $("job-progress").max = job.progress.total;
    $("job-progress").value = job.progress.done;
    if (["succeeded", "failed", "cancelled"].includes(job.status)) {
      $("cancel").hidden = true;
      if (job.status === "succeeded") {
        try { await renderResult(jobId, await api(`/v1/jobs/${jobId}/result`)); } catch (err) { show("job-error", err); }
      } else {
        show("job-error", { message: job.error ? `the job ${job.status}: ${job.error}` : `the job was ${job.status}` });
      }
      document.body.dataset.state = job.status; // tests wait for this
      return;
    }
    await new Promise((r) => setTimeout(r, 500));
  }
}

// --- a study's page -----------------------------------------------------------------------

// the study's results: robust controllers, tuning rules and tests (as the report shows them)
function renderStudy(doc) {
  $("study-results").hidden = false;
  const td = (v) => el("td", {}, v);
  const robust = [];
  for (const [plant, d] of Object.entries(doc.designs)) {
    for (const pt of d.pole_types) {
      const r = d.robust[pt];
      if (!r) { robust.push(el("tr", {}, td(plant), td(pt), el("td", { colspan: 6 }, "no stable sample"))); continue; }
      const rob = (d.robustness || {})[pt] || {};
      const ex = (r.measures || {}).exact || {};
      robust.push(el("tr", {}, td(plant), td(pt), td(fmt(r.Kp)), td(fmt(r.Ki)), td(fmt(r.Kd)), td(fmt(ex.Ms, 3)),
        td(fmt(rob.pade && rob.pade.max_allowable, 2)), td(fmt(rob.exact && rob.exact.max_allowable, 2))));
    }
  }
  $("study-robust").tBodies[0].replaceChildren(...robust);
  const rules = [];
  for (const [pt, byGain] of Object.entries(doc.tuning_rules || {})) {
    for (const [gain, r] of Object.entries(byGain)) {
      if (r.error) { rules.push(el("tr", {}, td(pt), td(gain), el("td", { colspan: 3 }, r.error))); continue; }
      const poly = r.terms.map((t, i) => `${fmt(r.coefficients[i])}·${t}`).join(" + ");
      rules.push(el("tr", {}, td(pt), td(`${gain} (${r.scaling})`), td(poly), td(fmt(r.adj_r2, 3)), td(r.n)));
    }
  }
  $("study-rules").tBodies[0].replaceChildren(...rules);
  const t = doc.tests || {}, tests = [];
  if (t.manova) tests.push(el("tr", {}, td("MANOVA (Pillai)"), td(t.variables.join(", ")), td(fmt(t.manova.pillai.value, 4)), td(fmt(t.manova.pillai.p, 3))));
  for (const [v, k] of Object.entries(t.kruskal || {})) tests.push(el("tr", {}, td("Kruskal–Wallis (Bonferroni)"), td(v), td(fmt(k.chi2, 4)), td(fmt(k.p_bonferroni, 3))));
  for (const [v, k] of Object.entries(t.ks || {})) tests.push(el("tr", {}, td("Kolmogorov–Smirnov"), td(v), td(fmt(k.statistic, 4)), td(fmt(k.p, 3))));
  $("study-tests").tBodies[0].replaceChildren(...tests);
}

async function followStudy(studyId) {
  $("study").hidden = false;
  $("study-title").textContent = `Study ${studyId.slice(0, 8)}`;
  for (;;) {
    let study;
    try {
      study = await api(`/v1/studies/${studyId}`);
    } catch (err) {
      show("study-error", err);
      return;
    }
    $("study-status").textContent = `${study.status}: ${study.progress.done} of ${study.progress.total} designs finished`;
    $("study-progress").max = study.progress.total;
    $("study-progress").value = study.progress.done;
    const rows = await Promise.all(Object.entries(study.jobs).map(async ([plant, jobId]) => {
      const job = await api(`/v1/jobs/${jobId}`);
      return el("tr", {}, el("td", {}, plant), el("td", {}, el("a", { href: `/ui/jobs/${jobId}` }, jobId.slice(0, 8))),
        el("td", {}, job.status), el("td", {}, `${job.progress.done}/${job.progress.total}`));
    }));
    $("study-jobs").tBodies[0].replaceChildren(...rows);
    if (["succeeded", "failed", "cancelled"].includes(study.status)) {
      if (study.status === "succeeded") {
        const links = [keyedLink(el("a", { href: `/v1/studies/${studyId}/result` }, "result (JSON)"))];
        if (study.request.report !== false) links.push(" · ", keyedLink(el("a", { href: `/v1/studies/${studyId}/report`, id: "study-report" }, "HTML report")));
        $("study-links").replaceChildren(...links);
        renderStudy(await api(`/v1/studies/${studyId}/result`));
      } else {
        show("study-error", { message: study.error ? `the study ${study.status}: ${study.error}` : `the study was ${study.status}` });
      }
      document.body.dataset.state = study.status;
      return;
    }
    await new Promise((r) => setTimeout(r, 800));
  }
}

// --- a certification's page -----------------------------------------------------------------

function renderCertification(doc) {
  $("cert-result").hidden = false;
  const td = (v) => el("td", {}, v);
  const bound = doc.ms_upper_bound;
  $("cert-verdict").className = doc.certified ? "verdict ok" : "verdict no";
  $("cert-verdict").textContent = doc.certified
    ? `CERTIFIED: every plant of the region is stable with the true delay and Ms ≤ ${fmt(bound, 4)}`
    : doc.stable_region
      ? `NOT CERTIFIED: stable over the region, but the target is not met (Ms ≤ ${fmt(bound, 4)})`
      : "NOT CERTIFIED: stability over the region is not proven";
  const extra = [];
  if (doc.max_ms !== null) extra.push(`target Ms ≤ ${fmt(doc.max_ms)}: ${doc.certified ? "met" : "not met"}`);
  if (doc.largest_certified_shrink !== undefined) extra.push(`the region shrunk about the nominal plant to ${Math.round(100 * doc.largest_certified_shrink)} % admits a certificate`);
  $("cert-notes").replaceChildren(...extra.map((t) => el("p", {}, t)));
  const w = doc.worst_plant || {};
  $("cert-region").tBodies[0].replaceChildren(...Object.entries(doc.region).map(([k, [lo, hi]]) =>
    el("tr", {}, td(k === "zeta" ? "ζ" : k), td(fmt(lo)), td(fmt(hi)), td(fmt(doc.nominal_plant[k])), td(fmt(w[k])))));
  const g = doc.gains, st = doc.standard || {}, n = doc.nominal;
  const rows = [el("tr", { class: "certified-row" }, td("certified"), ...[g.Kp, g.Ki, g.Kd, st.Kc, st.Ti, st.Td].map((v) => td(fmt(v))),
    td(`[${fmt(doc.ms_worst_found, 4)}, ${fmt(bound, 4)}]`), td(fmt(n.Ms, 3)), td(fmt(n.IAE_ld, 4)))];
  for (const [name, c] of Object.entries(doc.classical)) {
    if (!c.gains) { rows.push(el("tr", {}, td(name), el("td", { colspan: 9 }, c.reason || "not applicable"))); continue; }
    const cg = c.gains;
    // the standard form Kc (1 + 1/(Ti s) + Td s) of the rule's parallel gains
    rows.push(el("tr", {}, td(name), ...[cg.Kp, cg.Ki, cg.Kd, cg.Kp, cg.Kp / cg.Ki, cg.Kd / cg.Kp].map((v) => td(fmt(v))),
      td(c.ms_upper_bound === null ? (c.reason || "no proven bound") : `[${fmt(c.ms_worst_found, 4)}, ${fmt(c.ms_upper_bound, 4)}]`),
      td(""), td(fmt(c.nominal_IAE_ld, 4))));
  }
  $("cert-controllers").tBodies[0].replaceChildren(...rows);
  $("cert-method").textContent = `${doc.candidates.n} candidates (${doc.candidates.from}); the bound's gap ${fmt(100 * doc.method.gap, 2)} % after ${doc.method.boxes} boxes; ${fmt(doc.timing.total_s, 3)} s`;
}

async function followCertification(runId) {
  $("cert").hidden = false;
  $("cert-title").textContent = `Certification ${runId.slice(0, 8)}`;
  $("cert-json").href = `/v1/certifications/${runId}/result`;
  keyedLink($("cert-json"));
  for (;;) {
    let run;
    try {
      run = await api(`/v1/certifications/${runId}`);
    } catch (err) {
      show("cert-error", err);
      return;
    }
    const p = (run.request || {}).plant || {};
    if (p.name) $("cert-title").textContent = `Certification ${runId.slice(0, 8)}: ${p.name}`;
    $("cert-status").textContent = `${run.status}: ${run.progress.done} of ${run.progress.total} pieces done (more follow as the search goes on)`;
    $("cert-progress").max = run.progress.total;
    $("cert-progress").value = run.progress.done;
    if (["succeeded", "failed", "cancelled"].includes(run.status)) {
      if (run.status === "succeeded") {
        $("cert-status").textContent = `succeeded: ${run.progress.done} pieces`;
        try { renderCertification(await api(`/v1/certifications/${runId}/result`)); } catch (err) { show("cert-error", err); }
      } else {
        show("cert-error", { message: run.error ? `the certification ${run.status}: ${run.error}` : `the certification was ${run.status}` });
      }
      document.body.dataset.state = run.status;
      return;
    }
    await new Promise((r) => setTimeout(r, 500));
  }
}

// --- a fleet's page -----------------------------------------------------------------------

// a loop's row: what the table shows and sorts by (numbers sort as numbers, blanks last)
function fleetRow(d) {
  const m = d.model || {}, c = d.controller, p = m.plant || {};
  const st = (c && c.standard) || {}, me = (c && c.measures) || {};
  const simc = ((d.baselines || {}).SIMC || {}).measures || {};
  return {
    loop: d.loop, status: c ? "tuned" : d.reason_code, model: m.structure || "", dc_gain: m.dc_gain, L: p.L,
    Kc: st.Kc, Ti: st.Ti, Td: st.Td, Ms: me.Ms, IAE_ld: me.IAE_ld, SIMC_Ms: simc.Ms, SIMC_IAE_ld: simc.IAE_ld,
    controller: c ? c.source : "", recommended: (d.recommended && d.recommended.controller) || "",
  };
}

const FLEET_COLUMNS = [["loop", "loop"], ["status", "status"], ["model", "model"], ["dc_gain", "dc gain"], ["L", "L"],
  ["Kc", "Kc"], ["Ti", "Ti"], ["Td", "Td"], ["Ms", "Ms"], ["IAE_ld", "load IAE"], ["SIMC_Ms", "SIMC Ms"],
  ["SIMC_IAE_ld", "SIMC load IAE"], ["controller", "controller"], ["recommended", "recommended"]];

function renderFleet(doc) {
  $("fleet-result").hidden = false;
  const s = doc.summary;
  const not = Object.entries(s.not_tuned).map(([k, v]) => `${k} ${v}`).join(", ") || "none";
  $("fleet-summary").textContent = `${s.loops} loops: ${s.tuned} tuned, ${s.loops - s.tuned} not tuned (${not}); ${s.with_current} with a current controller`;
  $("fleet-ranking").replaceChildren(...s.ranking.slice(0, 20).map((r) => el("li", {}, el("a", { href: `#loop-${r.loop}`, "data-loop": r.loop }, r.loop), ` ${r.why}`)));
  for (const a of $("fleet-ranking").querySelectorAll("a")) a.addEventListener("click", () => showLoop(doc, a.dataset.loop));
  const rows = doc.loops.map((d) => [d, fleetRow(d)]);
  let key = null, dir = 1;
  const head = $("fleet-table").tHead;
  head.replaceChildren(el("tr", {}, ...FLEET_COLUMNS.map(([k, label]) => {
    const th = el("th", { "data-key": k, tabindex: "0", role: "button", "aria-sort": "none" }, label);
    const sortBy = () => {
      dir = key === k ? -dir : 1;
      key = k;
      for (const h of head.querySelectorAll("th")) h.setAttribute("aria-sort", h.dataset.key === k ? (dir > 0 ? "ascending" : "descending") : "none");
      draw();
    };
    th.addEventListener("click", sortBy);
    th.addEventListener("keydown", (e) => { if (e.key === "Enter") sortBy(); });
    return th;
  })));
  const value = (v) => (typeof v === "number" ? v : v === undefined || v === null || v === "" ? null : String(v));
  function draw() {
    const sorted = key === null ? rows : [...rows].sort(([, a], [, b]) => {
      const x = value(a[key]), y = value(b[key]);
      if (x === null || y === null) return (x === null) - (y === null);
      return (x < y ? -1 : x > y ? 1 : 0) * dir;
    });
    $("fleet-table").tBodies[0].replaceChildren(...sorted.map(([d, r]) => el("tr", { id: `loop-${d.loop}` },
      ...FLEET_COLUMNS.map(([k]) => el("td", {}, k === "loop"
        ? (() => { const a = el("a", { href: `#loop-${d.loop}` }, r.loop); a.addEventListener("click", () => showLoop(doc, d.loop)); return a; })()
        : typeof r[k] === "number" ? fmt(r[k], 4) : (r[k] ?? ""))))));
  }
  draw();
}

function showLoop(doc, loop) {
  const d = doc.loops.find((x) => x.loop === loop);
  if (!d) return;
  const box = $("fleet-loop-detail");
  box.hidden = false;
  const lines = [el("h3", {}, `Loop ${d.loop}`)];
  if (!d.controller) lines.push(el("p", { class: "warning" }, `not tuned: ${d.reason}`));
  if (d.model) {
    const p = d.model.parameters, ci = d.model.ci95;
    lines.push(el("p", {}, `${d.model.structure} model, NRMSE ${fmt(d.model.fit.nrmse, 3)} % over ${d.n} samples: ` +
      Object.entries(p).map(([k, v]) => `${k} ${fmt(v, 4)} [${fmt(ci[k][0], 3)}, ${ci[k][1] === null ? "∞" : fmt(ci[k][1], 3)}]`).join(", ")));
  }
  if (d.controller) {
    const c = d.controller, st = c.standard || {}, me = c.measures;
    lines.push(el("p", {}, `controller (${c.source}, ${c.action} acting): Kp ${fmt(c.gains.Kp, 4)}, Ki ${fmt(c.gains.Ki, 4)}, Kd ${fmt(c.gains.Kd, 4)}; ` +
      `Kc ${fmt(st.Kc, 4)}, Ti ${fmt(st.Ti, 4)}, Td ${fmt(st.Td, 4)}; Ms ${fmt(me.Ms, 3)}, Pm ${fmt(me.Pm, 3)}°, load IAE ${fmt(me.IAE_ld, 4)}`));
    if (d.recommended && d.recommended.reason) lines.push(el("p", { class: "muted" }, `recommended: ${d.recommended.reason}`));
  }
  for (const w of d.warnings) lines.push(el("p", { class: "warning" }, `warning: ${w}`));
  box.replaceChildren(...lines);
}

async function followFleet(fleetId) {
  $("fleet").hidden = false;
  $("fleet-title").textContent = `Fleet ${fleetId.slice(0, 8)}`;
  $("fleet-json").href = `/v1/fleets/${fleetId}/result`;
  $("fleet-csv").href = `/v1/fleets/${fleetId}/result.csv`;
  $("fleet-csv").dataset.download = `fleet-${fleetId.slice(0, 8)}.csv`;
  keyedLink($("fleet-json"));
  keyedLink($("fleet-csv"));
  for (;;) {
    let run;
    try {
      run = await api(`/v1/fleets/${fleetId}`);
    } catch (err) {
      show("fleet-page-error", err);
      return;
    }
    $("fleet-status").textContent = `${run.status}: ${run.progress.done} of ${run.progress.total} loops tuned`;
    $("fleet-progress").max = run.progress.total;
    $("fleet-progress").value = run.progress.done;
    if (["succeeded", "failed", "cancelled"].includes(run.status)) {
      if (run.status === "succeeded") {
        try { renderFleet(await api(`/v1/fleets/${fleetId}/result`)); } catch (err) { show("fleet-page-error", err); }
      } else {
        show("fleet-page-error", { message: run.error ? `the fleet ${run.status}: ${run.error}` : `the fleet was ${run.status}` });
      }
      document.body.dataset.state = run.status;
      return;
    }
    await new Promise((r) => setTimeout(r, 700));
  }
}

// --- start --------------------------------------------------------------------------------

$("api-key").value = localStorage.getItem(KEY) || "";
$("api-key").addEventListener("change", () => {
  localStorage.setItem(KEY, $("api-key").value.trim());
  location.reload();
});
const jobMatch = location.pathname.match(/^\/ui\/jobs\/([0-9a-f]{32})$/);
const studyMatch = location.pathname.match(/^\/ui\/studies\/([0-9a-f]{32})$/);
const certMatch = location.pathname.match(/^\/ui\/certifications\/([0-9a-f]{32})$/);
const fleetMatch = location.pathname.match(/^\/ui\/fleets\/([0-9a-f]{32})$/);
if (jobMatch) {
  followJob(jobMatch[1]);
} else if (studyMatch) {
  followStudy(studyMatch[1]);
} else if (certMatch) {
  followCertification(certMatch[1]);
} else if (fleetMatch) {
  followFleet(fleetMatch[1]);
} else {
  $("start").hidden = false;
  $("bench").addEventListener("change", pickBench);
  $("design-form").addEventListener("submit", submitDesign);
  $("identify").addEventListener("click", identifyCsv);
  $("fleet-submit").addEventListener("click", submitFleet);
  loadPlants()
    .then(() => { $("bench").value = "G5"; pickBench(); document.body.dataset.state = "ready"; })
    .catch((err) => show("plant-error", err));
  loadLists();
}
