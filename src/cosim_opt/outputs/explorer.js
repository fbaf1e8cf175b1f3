// The Level Diagrams explorer of report.html: plain JavaScript and SVG, no library, no
// network. Reads the run's front from <script id="explorer-data">; every design is one
// mark (data-design = its row in pareto.csv) in every panel and view.
(function () {
  "use strict";
  const D = JSON.parse(document.getElementById("explorer-data").textContent);
  const SVG = "http://www.w3.org/2000/svg";
  const n = D.F.length;
  const W = 300, H = 214, M = { l: 50, r: 22, t: 26, b: 36 };
  const NORM_NAMES = { "1": "‖J̄‖₁", "2": "‖J̄‖₂", "inf": "‖J̄‖∞" };
  const brushes = new Map();  // panel name -> Set of design indices inside its rectangle
  let norm = "2";

  function el(name, attrs, parent) {
    const e = document.createElementNS(SVG, name);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
    if (parent) parent.appendChild(e);
    return e;
  }
  function fmt(v) {
    if (v === null || v === undefined || !isFinite(v)) return "-";
    const a = Math.abs(v);
    return a !== 0 && (a >= 1e5 || a < 1e-3) ? v.toExponential(4) : (+v.toPrecision(5)).toString();
  }
  function span(lo, hi) { return hi > lo ? [lo, hi] : [lo - 0.5, hi + 0.5]; }

  // an axis of rounded ticks: the finest step of 1, 2 or 5 x 10^n that keeps at most
  // `intervals` of them, the domain widened to whole steps so that the ticks cover every value
  function niceAxis(lo, hi, intervals) {
    [lo, hi] = span(lo, hi);
    const base = Math.floor(Math.log10((hi - lo) / intervals));
    for (let n = base - 1; ; n++) {
      for (const m of [1, 2, 5]) {
        const step = n < 0 ? m / Math.pow(10, -n) : m * Math.pow(10, n);
        const first = Math.floor(lo / step + 1e-9), last = Math.ceil(hi / step - 1e-9);
        if (last - first > intervals) continue;
        const decimals = Math.max(0, -n);
        const ticks = [];
        for (let k = first; k <= last; k++) ticks.push(+(k * step).toFixed(Math.min(decimals, 20)));
        return { domain: [ticks[0], ticks[ticks.length - 1]], ticks, step, decimals };
      }
    }
  }
  function tickText(v, axis) {
    if (v === 0) return "0";
    if (axis.step >= 1e6 || axis.step < 1e-4) {
      return v.toExponential(Math.max(0, Math.floor(Math.log10(Math.abs(v))) - Math.floor(Math.log10(axis.step) + 1e-9)));
    }
    return v.toFixed(axis.decimals);
  }
  // every text of an svg moved (or squeezed) to lie inside it: nothing is cut at a panel's edge
  function keepInside(svg, width, height) {
    for (const t of svg.querySelectorAll("text")) {
      let b = t.getBBox();
      if (b.width > width - 2) {
        t.setAttribute("textLength", width - 2);
        t.setAttribute("lengthAdjust", "spacingAndGlyphs");
        b = t.getBBox();
      }
      const dx = b.x < 1 ? 1 - b.x : Math.min(0, width - 1 - (b.x + b.width));
      const dy = b.y < 1 ? 1 - b.y : Math.min(0, height - 1 - (b.y + b.height));
      if (dx) t.setAttribute("x", +t.getAttribute("x") + dx);
      if (dy) t.setAttribute("y", +t.getAttribute("y") + dy);
    }
  }
  function overlap(a, b) {
    return Math.max(0, Math.min(a.x + a.w, b.x + b.w) - Math.max(a.x, b.x))
         * Math.max(0, Math.min(a.y + a.h, b.y + b.h) - Math.max(a.y, b.y));
  }

  // ||Jbar||_p with Jbar as the run normalised it over the front: 0 an objective's best, 1 its worst
  function normOf(i, p) {
    const j = D.Jbar[i];
    if (p === "1") return j.reduce((s, v) => s + Math.abs(v), 0);
    if (p === "inf") return Math.max(...j.map(Math.abs));
    return Math.sqrt(j.reduce((s, v) => s + v * v, 0));
  }

  // a robust run's: each objective's and constraint's statistic, its standard errors, the bands
  const R0 = D.robust || null;
  const stat = (k) => (R0 ? R0.statistics[k] : undefined);
  const unitOf = (c, k) => (stat(D.objectives.length + k) === "P" ? "" : c.unit);  // a chance constraint's: a share
  const columns = [
    ...D.objectives.map((o, k) => ({ name: o.name, unit: o.unit, value: (i) => D.F[i][k], stat: stat(k),
                                     note: o.sense === "max" ? " (max)" : "" })),
    ...D.variables.map((v, k) => ({ name: v.name, unit: v.unit, value: (i) => D.X[i][k] })),
    ...D.constraints.map((c, k) => ({ name: c.name, unit: unitOf(c, k), value: (i) => D.C[i][k],
                                      stat: stat(D.objectives.length + k) })),
  ];

  // -- Level Diagram panels -------------------------------------------------------------
  const panels = [];
  function buildPanel(col, parent) {
    const values = [...Array(n).keys()].map(col.value);
    const x = niceAxis(Math.min(...values), Math.max(...values), 5);
    const svg = el("svg", { width: W, height: H, viewBox: `0 0 ${W} ${H}`, "data-panel": col.name,
                            "data-x-domain": x.domain.join(","), class: "panel" }, parent);
    el("rect", { class: "plot-area", x: M.l, y: M.t, width: W - M.l - M.r, height: H - M.t - M.b }, svg);
    const title = el("text", { x: (M.l + W - M.r) / 2, y: H - 5, "text-anchor": "middle", class: "axis-title" }, svg);
    const named = col.stat ? `${col.name} (${col.stat})` : col.name;
    title.textContent = (col.unit ? `${named} [${col.unit}]` : named) + (col.note || "");
    // the y-axis title horizontal, over the axis: legible without turning one's head
    const ylab = el("text", { x: 4, y: 14, class: "axis-title y-title" }, svg);
    const ticks = el("g", { class: "ticks" }, svg);
    const marks = el("g", {}, svg);
    const panel = { col, svg, x, xd: x.domain, values, ticks, ylab, circles: [], labels: [] };
    for (let i = 0; i < n; i++) {
      const c = el("circle", { class: "mark", r: D.labels[i] ? 5.5 : 3.5, "data-design": i }, marks);
      if (D.labels[i]) c.classList.add("pick");
      c.addEventListener("click", (ev) => { ev.stopPropagation(); showDetail(i); });
      panel.circles.push(c);
    }
    for (let i = 0; i < n; i++) {  // over every mark: a label is never hidden under another design
      if (!D.labels[i]) continue;
      const t = el("text", { class: "pick-label", "data-label-of": i }, marks);
      t.textContent = D.labels[i];
      panel.labels.push([i, t]);
    }
    attachBrush(panel);
    panels.push(panel);
  }
  function xpix(p, v) { return M.l + (v - p.xd[0]) / (p.xd[1] - p.xd[0]) * (W - M.l - M.r); }
  function ypix(p, v) { return H - M.b - (v - p.yd[0]) / (p.yd[1] - p.yd[0]) * (H - M.t - M.b); }
  function drawTicks(p) {
    p.ticks.replaceChildren();
    for (const [axis, a] of [["x", p.x], ["y", p.y]]) {
      for (const v of a.ticks) {
        const at = axis === "x" ? xpix(p, v) : ypix(p, v);
        el("line", axis === "x" ? { x1: at, x2: at, y1: M.t, y2: H - M.b + 3, class: "grid" }
                                : { x1: M.l - 3, x2: W - M.r, y1: at, y2: at, class: "grid" }, p.ticks);
        const t = axis === "x" ? el("text", { x: at, y: H - M.b + 13, "text-anchor": "middle" }, p.ticks)
                               : el("text", { x: M.l - 5, y: at + 3.5, "text-anchor": "end" }, p.ticks);
        t.setAttribute("class", `tick ${axis}-tick`);
        t.setAttribute("data-value", String(v));
        t.textContent = tickText(v, a);
      }
    }
  }
  // each pick's letter beside its mark, where it covers no pick's mark nor another letter
  function placeLabels(p) {
    const marks = p.labels.map(([i]) => ({ x: xpix(p, p.values[i]), y: ypix(p, p.norms[i]) }));
    const boxes = marks.map((m) => ({ x: m.x - 6.5, y: m.y - 6.5, w: 13, h: 13 }));
    const area = { x: M.l, y: M.t, w: W - M.l - M.r, h: H - M.t - M.b };
    const placed = [];
    p.labels.forEach(([, t], k) => {
      t.removeAttribute("textLength");
      t.setAttribute("x", 0); t.setAttribute("y", 0);
      const b = t.getBBox(), w = b.width, h = b.height, g = 8.5, m = marks[k];
      const candidates = [[g, -g - h], [g, -h / 2], [-g - w, -g - h], [-g - w, -h / 2], [g, g], [-g - w, g],
                          [-w / 2, -g - 3 - h], [-w / 2, g + 3]].map(([dx, dy]) => ({ x: m.x + dx, y: m.y + dy, w, h }));
      const cost = (c) => boxes.reduce((s, o) => s + overlap(c, o), 0) + placed.reduce((s, o) => s + overlap(c, o), 0)
                        + (w * h - overlap(c, area)) * 0.5;
      const best = candidates.reduce((a, c) => (cost(c) < cost(a) - 1e-9 ? c : a));
      placed.push(best);
      t.setAttribute("x", best.x - b.x); t.setAttribute("y", best.y - b.y);
    });
  }
  function layout() {
    const norms = [...Array(n).keys()].map((i) => normOf(i, norm));
    const y = niceAxis(0, Math.max(...norms) || 1, 6);
    for (const p of panels) {
      p.y = y;
      p.yd = y.domain;
      p.norms = norms;
      p.svg.setAttribute("data-y-domain", y.domain.join(","));
      p.svg.setAttribute("data-norm", norm);
      p.ylab.textContent = NORM_NAMES[norm];
      p.circles.forEach((c, i) => { c.setAttribute("cx", xpix(p, p.values[i])); c.setAttribute("cy", ypix(p, norms[i])); });
      drawTicks(p);
      placeLabels(p);
      keepInside(p.svg, W, H);
    }
  }

  // -- brushing: rectangles select, several panels intersect ------------------------------
  function svgPoint(svg, ev) {
    const pt = svg.createSVGPoint();
    pt.x = ev.clientX; pt.y = ev.clientY;
    return pt.matrixTransform(svg.getScreenCTM().inverse());
  }
  function attachBrush(p) {
    let start = null, rect = null;
    p.svg.addEventListener("pointerdown", (ev) => {
      if (ev.target.classList && ev.target.classList.contains("mark")) return;
      start = svgPoint(p.svg, ev);
      rect = el("rect", { class: "brush", x: start.x, y: start.y, width: 0, height: 0 }, p.svg);
      p.svg.setPointerCapture(ev.pointerId);
    });
    p.svg.addEventListener("pointermove", (ev) => {
      if (!start) return;
      const q = svgPoint(p.svg, ev);
      rect.setAttribute("x", Math.min(start.x, q.x)); rect.setAttribute("y", Math.min(start.y, q.y));
      rect.setAttribute("width", Math.abs(q.x - start.x)); rect.setAttribute("height", Math.abs(q.y - start.y));
    });
    p.svg.addEventListener("pointerup", (ev) => {
      if (!start) return;
      const q = svgPoint(p.svg, ev);
      const [x0, x1] = [Math.min(start.x, q.x), Math.max(start.x, q.x)];
      const [y0, y1] = [Math.min(start.y, q.y), Math.max(start.y, q.y)];
      start = null;
      p.svg.querySelectorAll("rect.brush").forEach((r) => r.remove());
      if (x1 - x0 < 3 && y1 - y0 < 3) return;  // a click, not a rectangle
      el("rect", { class: "brush", x: x0, y: y0, width: x1 - x0, height: y1 - y0 }, p.svg);
      const inside = new Set();
      for (let i = 0; i < n; i++) {
        const cx = xpix(p, p.values[i]), cy = ypix(p, p.norms[i]);
        if (cx >= x0 && cx <= x1 && cy >= y0 && cy <= y1) inside.add(i);
      }
      brushes.set(p.col.name, inside);
      refreshSelection();
    });
  }
  function selection() {
    if (brushes.size === 0) return null;
    let out = null;
    for (const s of brushes.values()) out = out === null ? new Set(s) : new Set([...out].filter((i) => s.has(i)));
    return out;
  }
  function refreshSelection() {
    const sel = selection();
    document.querySelectorAll("[data-design]").forEach((e) => {
      const i = +e.getAttribute("data-design");
      const on = sel !== null && sel.has(i);
      e.setAttribute("data-selected", on ? "true" : "false");
      e.classList.toggle("faded", sel !== null && !on);
    });
    document.getElementById("selection-count").textContent =
      sel === null ? `no selection (${n} designs)` : `${sel.size} of ${n} designs selected`;
    document.getElementById("export-csv").disabled = sel === null || sel.size === 0;
  }
  function reset() {
    brushes.clear();
    document.querySelectorAll("rect.brush").forEach((r) => r.remove());
    refreshSelection();
  }

  // -- scatter matrix and parallel coordinates of the same designs --------------------------
  function buildScatter(parent) {
    const k = D.objectives.length, S = 150, m = 8;
    for (let a = 0; a < k; a++) {
      for (let b = 0; b < k; b++) {
        const svg = el("svg", { width: S, height: S, "data-view": "scatter", "data-pair": `${D.objectives[b].name},${D.objectives[a].name}`,
                                class: "scatter" }, parent);
        el("rect", { class: "plot-area", x: m, y: m, width: S - 2 * m, height: S - 2 * m }, svg);
        if (a === b) {
          const t = el("text", { x: S / 2, y: S / 2, "text-anchor": "middle", class: "axis-title" }, svg);
          t.textContent = D.objectives[a].name;
          keepInside(svg, S, S);
          continue;
        }
        const xs = D.F.map((f) => f[b]), ys = D.F.map((f) => f[a]);
        const xd = span(Math.min(...xs), Math.max(...xs)), yd = span(Math.min(...ys), Math.max(...ys));
        for (let i = 0; i < n; i++) {
          const c = el("circle", { class: "mark", r: 2.5, "data-design": i,
                                   cx: m + (xs[i] - xd[0]) / (xd[1] - xd[0]) * (S - 2 * m),
                                   cy: S - m - (ys[i] - yd[0]) / (yd[1] - yd[0]) * (S - 2 * m) }, svg);
          c.addEventListener("click", () => showDetail(i));
        }
      }
      parent.appendChild(document.createElement("br"));
    }
  }
  function buildParallel(parent) {
    const axes = [...D.variables.map((v, k) => ({ name: v.name, value: (i) => D.X[i][k] })),
                  ...D.objectives.map((o, k) => ({ name: o.name, value: (i) => D.F[i][k] }))];
    const PW = Math.max(600, 90 * axes.length), PH = 260, m = { l: 40, r: 40, t: 20, b: 30 };
    const svg = el("svg", { width: PW, height: PH, "data-view": "parallel", class: "parallel" }, parent);
    const xs = axes.map((_, j) => m.l + j * (PW - m.l - m.r) / Math.max(1, axes.length - 1));
    const domains = axes.map((a) => { const v = [...Array(n).keys()].map(a.value); return span(Math.min(...v), Math.max(...v)); });
    axes.forEach((a, j) => {
      el("line", { x1: xs[j], x2: xs[j], y1: m.t, y2: PH - m.b, class: "axis" }, svg);
      const t = el("text", { x: xs[j], y: PH - 10, "text-anchor": "middle", class: "axis-title" }, svg);
      t.textContent = a.name;
    });
    for (let i = 0; i < n; i++) {
      const pts = axes.map((a, j) => `${xs[j]},${PH - m.b - (a.value(i) - domains[j][0]) / (domains[j][1] - domains[j][0]) * (PH - m.t - m.b)}`);
      const line = el("polyline", { points: pts.join(" "), class: "line", "data-design": i }, svg);
      line.addEventListener("click", () => showDetail(i));
    }
    keepInside(svg, PW, PH);
  }

  // -- one design in detail: values, its letter, its time responses, its SSV -------------------
  function ssv(i) {
    const esc = (s) => String(s).replace(/&/g, "&amp;").replace(/"/g, "&quot;").replace(/</g, "&lt;");
    const values = { ...D.fixed };
    D.variables.forEach((v, k) => { values[v.name] = D.X[i][k]; });
    const rows = Object.entries(values).map(([k, v]) =>
      `    <ssv:Parameter name="${esc(k)}"><ssv:Real value="${v}"/></ssv:Parameter>`);
    return ['<?xml version="1.0" encoding="UTF-8"?>',
            `<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="${esc(D.study + " " + (D.labels[i] || "row" + i))}">`,
            "  <ssv:Parameters>", ...rows, "  </ssv:Parameters>", "</ssv:ParameterSet>", ""].join("\n");
  }
  // band: a robust run's [5 %, 95 %] of the design's samples, shaded under its median
  function chart(parent, title, times, design, reference, unit, band) {
    const CW = 420, CH = 166, m = { l: 56, r: 14, t: 20, b: 34 };
    const svg = el("svg", { width: CW, height: CH, class: "response" }, parent);
    const all = band ? design.concat(reference, band[0], band[1]) : design.concat(reference);
    const y = niceAxis(Math.min(...all), Math.max(...all), 4), x = niceAxis(times[0], times[times.length - 1], 8);
    const [yd, xd] = [y.domain, x.domain];
    const px = (t) => m.l + (t - xd[0]) / (xd[1] - xd[0]) * (CW - m.l - m.r);
    const py = (v) => CH - m.b - (v - yd[0]) / (yd[1] - yd[0]) * (CH - m.t - m.b);
    el("rect", { class: "plot-area", x: m.l, y: m.t, width: CW - m.l - m.r, height: CH - m.t - m.b }, svg);
    for (const v of y.ticks) {
      el("line", { x1: m.l - 3, x2: CW - m.r, y1: py(v), y2: py(v), class: "grid" }, svg);
      const l = el("text", { x: m.l - 5, y: py(v) + 3.5, "text-anchor": "end", class: "tick y-tick", "data-value": v }, svg);
      l.textContent = tickText(v, y);
    }
    for (const v of x.ticks) {
      el("line", { x1: px(v), x2: px(v), y1: m.t, y2: CH - m.b + 3, class: "grid" }, svg);
      const l = el("text", { x: px(v), y: CH - m.b + 13, "text-anchor": "middle", class: "tick x-tick", "data-value": v }, svg);
      l.textContent = tickText(v, x);
    }
    const path = (ys) => ys.map((v, k) => `${px(times[k]).toFixed(1)},${py(v).toFixed(1)}`).join(" ");
    if (band) {  // up along the 95 % line, back along the 5 % one
      const back = band[0].map((v, k) => `${px(times[k]).toFixed(1)},${py(v).toFixed(1)}`).reverse().join(" ");
      el("polygon", { points: `${path(band[1])} ${back}`, class: "band", "data-output": title }, svg);
    }
    el("polyline", { points: path(reference), class: "reference-line" }, svg);
    el("polyline", { points: path(design), class: "design-line" }, svg);
    const t = el("text", { x: m.l, y: 13, class: "axis-title" }, svg);
    t.textContent = `${title} [${unit || "-"}]`;
    const l = el("text", { x: (m.l + CW - m.r) / 2, y: CH - 3, "text-anchor": "middle", class: "axis-title" }, svg);
    l.textContent = "time [s]";
    keepInside(svg, CW, CH);
  }
  function showDetail(i) {
    const box = document.getElementById("design-detail");
    box.replaceChildren();
    box.setAttribute("data-design", i);
    const h = document.createElement("h3");
    h.textContent = `Design ${i} (row ${i} of pareto.csv)` + (D.labels[i] ? `: Table-2 design ${D.labels[i]}` : "");
    box.appendChild(h);
    const table = document.createElement("table");
    const se = (k) => (R0 ? R0.errors[i][k] : undefined);
    const rows = [...D.variables.map((v, k) => ["design variable", v.name, D.X[i][k], v.unit]),
                  ...D.objectives.map((o, k) => ["objective", o.name, D.F[i][k], o.unit, se(k), stat(k)]),
                  ...D.constraints.map((c, k) => ["constraint", c.name, D.C[i][k], unitOf(c, k), se(D.objectives.length + k),
                                                  stat(D.objectives.length + k)])];
    table.innerHTML = R0 ? "<thead><tr><th>kind</th><th>name</th><th>statistic</th><th>value</th><th>± se</th><th>unit</th></tr></thead>"
                         : "<thead><tr><th>kind</th><th>name</th><th>value</th><th>unit</th></tr></thead>";
    const body = document.createElement("tbody");
    for (const [kind, name, value, unit, error, statistic] of rows) {
      const tr = document.createElement("tr");
      const cells = R0 ? [kind, name, statistic || "", fmt(value), error === undefined ? "" : "± " + fmt(error), unit || ""]
                       : [kind, name, fmt(value), unit || ""];
      for (const cell of cells) { const td = document.createElement("td"); td.textContent = cell; tr.appendChild(td); }
      tr.setAttribute("data-name", name);
      tr.setAttribute("data-value", String(value));
      if (error !== undefined) tr.setAttribute("data-se", String(error));
      body.appendChild(tr);
    }
    table.appendChild(body);
    box.appendChild(table);
    if (R0) {
      const p = document.createElement("p");
      p.className = "note";
      p.id = "samples-note";
      p.textContent = `Each objective and constraint is a statistic over ${R0.samples} samples, ± its standard error.`;
      box.appendChild(p);
    }
    const a = document.createElement("a");
    a.id = "download-ssv";
    a.textContent = "download this design as an SSP parameter set (.ssv)";
    a.download = `${D.study}_${D.labels[i] || "row" + i}.ssv`.replace(/[^A-Za-z0-9._-]/g, "_");
    a.href = "data:application/xml;charset=utf-8," + encodeURIComponent(ssv(i));
    box.appendChild(a);
    const R = D.responses;
    for (const c of R.cases) {
      if (!R.outputs[c].length) continue;  // a load case whose objectives are all derived
      const head = document.createElement("h4");
      head.textContent = R0 ? `load case ${c}: this design's median (solid) and 5–95 % band over ${R0.samples} `
                              + "samples (shaded) against the reference design's median (dashed)"
                            : `load case ${c}: this design (solid) against the reference design (dashed)`;
      box.appendChild(head);
      for (const o of R.outputs[c]) {
        chart(box, o, R.times[c], R.designs[i][c][o], R.reference[c][o], R.units[o], R0 ? R0.bands[i][c][o] : undefined);
      }
    }
  }

  // -- CSV of the selection, in pareto.csv's columns ----------------------------------------
  function exportCsv() {
    const sel = selection();
    if (!sel) return;
    const text = [D.csv_header, ...[...sel].sort((a, b) => a - b).map((i) => D.csv_rows[i])].join("\r\n") + "\r\n";
    const a = document.createElement("a");
    a.download = `${D.study}_selection.csv`;
    a.href = "data:text/csv;charset=utf-8," + encodeURIComponent(text);
    document.body.appendChild(a);
    a.click();
    a.remove();
  }

  const grid = document.getElementById("level-panels");
  columns.forEach((col) => buildPanel(col, grid));
  buildScatter(document.getElementById("scatter-view"));
  buildParallel(document.getElementById("parallel-view"));
  document.getElementById("norm").addEventListener("change", (ev) => { norm = ev.target.value; layout(); });
  document.getElementById("reset").addEventListener("click", reset);
  document.getElementById("export-csv").addEventListener("click", exportCsv);
  layout();
  refreshSelection();
  document.body.setAttribute("data-explorer", "ready");
})();
