// The belief view's front end: one ES module for both homes of the view (the anywidget widget in
// JupyterLab and the page of `bnrl serve`). It reads two values from `model` ("view": the drawing, "beliefs":
// every node's numbers), redraws on "change:beliefs", and sends the user's actions with model.send({...}).
// Everything it draws carries its style as SVG attributes, so an exported SVG or PNG looks as on screen.

const NS = "http://www.w3.org/2000/svg";
const COLORS = { bar: "#4c78a8", whisker: "#1f2d3d", point: "#111", evidence: "#2b6cb0", do: "#d9480f",
                 chosen: "#f6c343", box: "#ffffff", border: "#9aa5b1", text: "#1f2d3d" };

function svgEl(tag, attrs = {}, parent = null) {
  const e = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

function htmlEl(tag, attrs = {}, parent = null, text = null) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== null) e.textContent = text;
  if (parent) parent.appendChild(e);
  return e;
}

const fmt = (x) => (Math.abs(x) >= 1000 || (Math.abs(x) < 0.001 && x !== 0) ? x.toExponential(2) : x.toFixed(3));

function download(name, blob) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.appendChild(a);
  a.click();
  setTimeout(() => { URL.revokeObjectURL(a.href); a.remove(); }, 1000);
}

function render({ model, el }) {
  el.innerHTML = "";
  const root = htmlEl("div", { class: "bnrl-belief" }, el);
  const bar = htmlEl("div", { class: "bnrl-bv-toolbar" }, root);
  const modeBtn = htmlEl("button", { class: "bnrl-bv-mode", title: "what a click on a state sets " +
                                     "(shift-click always sets do())" }, bar, "click sets: evidence");
  const reset = htmlEl("button", { class: "bnrl-bv-reset" }, bar, "reset");
  const svgBtn = htmlEl("button", { class: "bnrl-bv-export-svg" }, bar, "SVG");
  const pngBtn = htmlEl("button", { class: "bnrl-bv-export-png" }, bar, "PNG");
  const jsonBtn = htmlEl("button", { class: "bnrl-bv-export-query" }, bar, "query JSON");
  const status = htmlEl("span", { class: "bnrl-bv-status" }, bar);
  const error = htmlEl("div", { class: "bnrl-bv-error", role: "alert" }, root);
  const editor = htmlEl("div", { class: "bnrl-bv-editor" }, root);
  const canvas = htmlEl("div", { class: "bnrl-bv-canvas" }, root);
  const table = htmlEl("table", { class: "bnrl-bv-assignments" }, root);
  const tip = htmlEl("div", { class: "bnrl-bv-tooltip" }, root);
  let mode = "evidence";
  modeBtn.onclick = () => {
    mode = mode === "evidence" ? "do" : "evidence";
    modeBtn.textContent = `click sets: ${mode === "do" ? "do()" : "evidence"}`;
    modeBtn.dataset.mode = mode;
  };
  modeBtn.dataset.mode = mode;
  reset.onclick = () => model.send({ action: "reset" });

  const view = model.get("view");
  const width = Math.max(view.width, 640);
  const svg = svgEl("svg", { xmlns: NS, width, height: view.height + 36,
                             viewBox: `0 0 ${width} ${view.height + 36}`, class: "bnrl-bv-svg",
                             "font-family": "sans-serif" }, canvas);
  svgEl("rect", { x: 0, y: 0, width, height: view.height + 36, fill: "#fbfcfd" }, svg);
  const defs = svgEl("defs", {}, svg);
  const marker = svgEl("marker", { id: "bnrl-arrow", viewBox: "0 0 10 10", refX: 10, refY: 5, markerWidth: 7,
                                   markerHeight: 7, orient: "auto-start-reverse" }, defs);
  svgEl("path", { d: "M 0 0 L 10 5 L 0 10 z", fill: "#4a5568" }, marker);
  const caption = svgEl("text", { x: 8, y: view.height + 12, "font-size": 11, fill: "#4a5568",
                                  class: "bnrl-bv-caption" }, svg);
  const legend = svgEl("text", { x: 8, y: view.height + 27, "font-size": 10, fill: "#4a5568" }, svg);
  const box = Object.fromEntries(view.nodes.map((n) => [n.id, n]));
  const edgeLayer = svgEl("g", { class: "bnrl-bv-edges" }, svg);
  const edgePaths = [];
  for (const e of view.edges) {
    const a = box[e.source], b = box[e.target];
    const x1 = a.x + a.w / 2, y1 = a.y + a.h, x2 = b.x + b.w / 2, y2 = b.y;
    const dy = Math.max(20, (y2 - y1) / 2);
    const opacity = e.strength === null ? 0.8 : 0.1 + 0.9 * e.strength;
    const path = svgEl("path", { d: `M ${x1} ${y1} C ${x1} ${y1 + dy}, ${x2} ${y2 - dy}, ${x2} ${y2}`,
                                 fill: "none", stroke: "#4a5568", "stroke-width": 1.4, "stroke-opacity": opacity,
                                 "marker-end": "url(#bnrl-arrow)", class: "bnrl-bv-edge",
                                 "data-source": e.source, "data-target": e.target }, edgeLayer);
    edgePaths.push([e, path, opacity]);
    if (e.strength !== null) svgEl("title", {}, path).textContent =
      `${e.source} -> ${e.target}: arc strength ${e.strength.toFixed(2)}`;
  }
  const nodeLayer = svgEl("g", { class: "bnrl-bv-nodes" }, svg);
  const groups = {};
  for (const n of view.nodes) {
    const g = svgEl("g", { class: "bnrl-node", "data-node": n.id, transform: `translate(${n.x},${n.y})` },
                    nodeLayer);
    groups[n.id] = g;
  }

  function showTip(evt, text) {
    tip.textContent = text;
    tip.style.display = "block";
    const r = root.getBoundingClientRect();
    tip.style.left = `${evt.clientX - r.left + 12}px`;
    tip.style.top = `${evt.clientY - r.top + 12}px`;
  }
  const hideTip = () => { tip.style.display = "none"; };

  function openEditor(id, b) {
    editor.innerHTML = "";
    editor.style.display = "block";
    htmlEl("span", {}, editor, `${id} = `);
    const input = htmlEl("input", { type: "number", step: "any", class: "bnrl-bv-value",
                                    value: String((b.evidence[id] ?? b.do[id] ?? b.nodes[id].mean).toFixed(3)) },
                         editor);
    const send = (m) => { model.send({ action: "set", node: id, value: Number(input.value), mode: m });
                          editor.style.display = "none"; };
    htmlEl("button", { class: "bnrl-bv-observe" }, editor, "observe").onclick = () => send("evidence");
    htmlEl("button", { class: "bnrl-bv-do" }, editor, "do()").onclick = () => send("do");
    htmlEl("button", { class: "bnrl-bv-clear" }, editor, "clear").onclick = () => {
      model.send({ action: "clear", node: id }); editor.style.display = "none"; };
    htmlEl("button", {}, editor, "cancel").onclick = () => { editor.style.display = "none"; };
    input.focus();
  }

  function drawNode(n, b) {
    const g = groups[n.id];
    while (g.firstChild) g.removeChild(g.firstChild);
    const observed = n.id in b.evidence, set = n.id in b.do;
    g.setAttribute("class", `bnrl-node${observed ? " observed" : ""}${set ? " intervened" : ""}`);
    svgEl("rect", { width: n.w, height: n.h, rx: 5, fill: COLORS.box,
                    stroke: set ? COLORS.do : observed ? COLORS.evidence : COLORS.border,
                    "stroke-width": set || observed ? 3 : 1, "stroke-dasharray": set ? "6 3" : "none" }, g);
    svgEl("rect", { width: n.w, height: 18, rx: 5, fill: set ? COLORS.do : observed ? COLORS.evidence : "#e9eef3" }, g);
    const title = svgEl("text", { x: 6, y: 13, "font-size": 11, "font-weight": "bold",
                                  fill: set || observed ? "#fff" : COLORS.text }, g);
    title.textContent = (set ? "do " : observed ? "obs " : "") + n.id;
    const d = b.nodes[n.id];
    if (n.states) {
      const labelW = 58, barX = 62, barW = n.w - barX - 40;
      n.states.forEach((s, k) => {
        const y = 20 + 15 * k;
        const chosen = (observed && b.evidence[n.id] === s) || (set && b.do[n.id] === s);
        const row = svgEl("g", { class: "bnrl-state", "data-node": n.id, "data-state": s,
                                 "data-mean": d.mean[k], "data-point": d.point[k], "data-lower": d.lower[k],
                                 "data-upper": d.upper[k], cursor: "pointer" }, g);
        svgEl("rect", { x: 1, y, width: n.w - 2, height: 15, fill: chosen ? COLORS.chosen : "transparent" }, row);
        const label = svgEl("text", { x: 6, y: y + 11, "font-size": 10, fill: COLORS.text }, row);
        label.textContent = s.length > 9 ? s.slice(0, 8) + "…" : s;
        svgEl("rect", { x: barX, y: y + 3, width: Math.max(0, d.mean[k] * barW), height: 9,
                        fill: set ? COLORS.do : observed ? COLORS.evidence : COLORS.bar, "fill-opacity": 0.85 }, row);
        const lo = barX + d.lower[k] * barW, hi = barX + d.upper[k] * barW;
        svgEl("line", { x1: lo, x2: hi, y1: y + 7.5, y2: y + 7.5, stroke: COLORS.whisker, "stroke-width": 1.2 }, row);
        svgEl("line", { x1: lo, x2: lo, y1: y + 4, y2: y + 11, stroke: COLORS.whisker, "stroke-width": 1.2 }, row);
        svgEl("line", { x1: hi, x2: hi, y1: y + 4, y2: y + 11, stroke: COLORS.whisker, "stroke-width": 1.2 }, row);
        const value = svgEl("text", { x: n.w - 4, y: y + 11, "font-size": 10, "text-anchor": "end",
                                      fill: COLORS.text, class: "bnrl-value" }, row);
        value.textContent = d.mean[k].toFixed(3);
        const text = `P(${n.id}=${s}) = ${fmt(d.mean[k])}, ${Math.round(b.level * 100)}% interval ` +
                     `[${fmt(d.lower[k])}, ${fmt(d.upper[k])}], posterior-mean network ${fmt(d.point[k])}`;
        svgEl("title", {}, row).textContent = text;
        row.addEventListener("mousemove", (evt) => showTip(evt, text));
        row.addEventListener("mouseleave", hideTip);
        row.addEventListener("click", (evt) => {
          const m = evt.shiftKey || evt.altKey || evt.metaKey ? "do" : mode;
          const current = m === "do" ? b.do[n.id] : b.evidence[n.id];
          model.send(current === s ? { action: "clear", node: n.id } : { action: "set", node: n.id, state: s, mode: m });
        });
      });
    } else {
      const y = 20, x0 = 6, w = n.w - 12;
      const lo = d.point - 3 * Math.max(d.spread, 1e-9), hi = d.point + 3 * Math.max(d.spread, 1e-9);
      const lo2 = Math.min(lo, d.lower), hi2 = Math.max(hi, d.upper);
      const sx = (v) => x0 + ((v - lo2) / (hi2 - lo2 || 1)) * w;
      const row = svgEl("g", { class: "bnrl-state", "data-node": n.id, "data-mean": d.mean, "data-point": d.point,
                               "data-lower": d.lower, "data-upper": d.upper, "data-spread": d.spread,
                               cursor: "pointer" }, g);
      svgEl("rect", { x: 1, y, width: n.w - 2, height: 30, fill: "transparent" }, row);
      svgEl("line", { x1: sx(d.point - d.spread), x2: sx(d.point + d.spread), y1: y + 8, y2: y + 8,
                      stroke: "#a0aec0", "stroke-width": 5 }, row);
      svgEl("line", { x1: sx(d.lower), x2: sx(d.upper), y1: y + 8, y2: y + 8,
                      stroke: set ? COLORS.do : observed ? COLORS.evidence : COLORS.bar, "stroke-width": 3 }, row);
      svgEl("line", { x1: sx(d.mean), x2: sx(d.mean), y1: y + 2, y2: y + 14, stroke: COLORS.point,
                      "stroke-width": 1.5 }, row);
      for (const [v, anchor] of [[lo2, "start"], [hi2, "end"]]) {
        svgEl("text", { x: sx(v), y: y + 19, "font-size": 7, fill: "#718096", "text-anchor": anchor }, row)
          .textContent = fmt(v);
      }
      const value = svgEl("text", { x: 6, y: y + 28, "font-size": 10, fill: COLORS.text, class: "bnrl-value" }, row);
      value.textContent = `mean ${fmt(d.mean)} [${fmt(d.lower)}, ${fmt(d.upper)}]`;
      const text = `E[${n.id}] = ${fmt(d.mean)}, ${Math.round(b.level * 100)}% interval [${fmt(d.lower)}, ` +
                   `${fmt(d.upper)}]; sd of ${n.id} ${fmt(d.spread)} (grey: mean ± 1 sd)`;
      svgEl("title", {}, row).textContent = text;
      row.addEventListener("mousemove", (evt) => showTip(evt, text));
      row.addEventListener("mouseleave", hideTip);
      row.addEventListener("click", () => openEditor(n.id, b));
    }
  }

  function drawTable(b) {
    table.innerHTML = "";
    const head = htmlEl("tr", {}, table);
    for (const h of ["node", "kind", "state / value", ""]) htmlEl("th", {}, head, h);
    const rows = [...Object.entries(b.evidence).map(([k, v]) => [k, "evidence", v]),
                  ...Object.entries(b.do).map(([k, v]) => [k, "do()", v])];
    if (!rows.length) {
      const tr = htmlEl("tr", {}, table);
      htmlEl("td", { colspan: 4, class: "bnrl-bv-none" }, tr, "no evidence, no intervention: the prior beliefs");
    }
    for (const [k, kind, v] of rows) {
      const tr = htmlEl("tr", { "data-node": k, "data-kind": kind }, table);
      htmlEl("td", {}, tr, k);
      htmlEl("td", {}, tr, kind);
      htmlEl("td", {}, tr, typeof v === "number" ? fmt(v) : String(v));
      const td = htmlEl("td", {}, tr);
      htmlEl("button", { class: "bnrl-bv-remove", title: `clear ${k}` }, td, "×").onclick =
        () => model.send({ action: "clear", node: k });
    }
  }

  function drawEdges(b) {  // do(X) cuts the arcs into X: drawn dashed and faint (the mutilated graph)
    for (const [e, path, opacity] of edgePaths) {
      const cut = e.target in b.do;
      path.setAttribute("stroke-dasharray", cut ? "4 4" : "none");
      path.setAttribute("stroke-opacity", cut ? Math.min(opacity, 0.25) : opacity);
      path.setAttribute("class", cut ? "bnrl-bv-edge cut" : "bnrl-bv-edge");
    }
  }

  function redraw() {
    const b = model.get("beliefs");
    drawEdges(b);
    for (const n of view.nodes) drawNode(n, b);
    drawTable(b);
    const cond = [...Object.entries(b.evidence).map(([k, v]) => `${k}=${typeof v === "number" ? fmt(v) : v}`),
                  ...Object.entries(b.do).map(([k, v]) => `do(${k}=${typeof v === "number" ? fmt(v) : v})`)];
    caption.textContent = `${b.name}: ${cond.length ? "given " + cond.join(", ") : "prior beliefs"}`;
    legend.textContent = `bar: posterior mean; whisker: ${b.interval}`;
    status.textContent = `${view.nodes.length} nodes answered in ${b.ms} ms`;
    error.textContent = b.error ? `refused: ${b.error}` : "";
    error.style.display = b.error ? "block" : "none";
    root.dataset.version = String(Number(root.dataset.version || 0) + 1);
  }

  function svgText() {
    const clone = svg.cloneNode(true);
    clone.querySelectorAll("title").forEach((t) => t.remove());
    return new XMLSerializer().serializeToString(clone);
  }
  svgBtn.onclick = () => download("belief_view.svg", new Blob([svgText()], { type: "image/svg+xml" }));
  pngBtn.onclick = () => {
    const img = new Image();
    img.onload = () => {
      const c = document.createElement("canvas");
      c.width = 2 * svg.width.baseVal.value; c.height = 2 * svg.height.baseVal.value;
      const ctx = c.getContext("2d");
      ctx.scale(2, 2);
      ctx.drawImage(img, 0, 0);
      c.toBlob((blob) => download("belief_view.png", blob), "image/png");
    };
    img.src = "data:image/svg+xml;charset=utf-8," + encodeURIComponent(svgText());
  };
  jsonBtn.onclick = () => download("query.json", new Blob([JSON.stringify(model.get("beliefs").query, null, 2)],
                                                          { type: "application/json" }));
  model.on("change:beliefs", redraw);
  redraw();
  return () => model.off && model.off("change:beliefs", redraw);
}

export default { render };
