// The Map panel: the network of routes (an SVG of the taught paths, junctions and places),
// where the robot is (the running leg's route and `taught_distance_m` from the telemetry's
// `nav`), the planned path (of the mission under way, or the preview before "Go" is
// confirmed; the leg being driven stands out), the places and junctions listed with delete
// buttons, and "Name a place here". A place is sent to by "Go" or by a tap on it on the map,
// each time with a confirm showing the plan. Owns `state` = {map, robot, plan}; the map is
// read afresh on every change.
import { api } from "./api.js";
import { pathBetween, pointAt, svgD } from "./map_geometry.js";
import { $, el, fmt, show } from "./util.js";

const SVG = "http://www.w3.org/2000/svg";
const POLL_MS = 1000;
/** Sizes on screen (CSS px), whatever the map's extent. */
const LINE_PX = 2.5, NODE_PX = 4.5, HIT_PX = 14, ROBOT_PX = 7, LABEL_PX = 11;

function svgEl(tag, attrs, title) {
  const node = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (title !== undefined) {
    const t = document.createElementNS(SVG, "title");
    t.textContent = title;
    node.append(t);
  }
  return node;
}

/** The map's extent (m) and metres per CSS pixel of `svg` showing it. */
function frame(svg, map) {
  const points = map.routes.flatMap((r) => r.path).concat(map.nodes.map((n) => [n.x_m, n.y_m]));
  if (!points.length) return null;
  const xs = points.map((p) => p[0]), ys = points.map((p) => p[1]);
  const pad = 3;
  const x0 = Math.min(...xs) - pad, y0 = Math.min(...ys) - pad;
  const w = Math.max(...xs) + pad - x0, h = Math.max(...ys) + pad - y0;
  const box = svg.getBoundingClientRect();
  const perPx = box.width > 0 && box.height > 0 ? Math.max(w / box.width, h / box.height) : Math.max(w, h) / 300;
  return { viewBox: `${x0} ${-(y0 + h)} ${w} ${h}`, perPx };
}

/** A leg's words: "→ route 2, 4.0 m" ("↩" in reverse). */
function legWords(g) {
  return `${g.direction === "reverse" ? "↩" : "→"} route ${g.route_id}, ${Math.abs(g.to_m - g.from_m).toFixed(1)} m`;
}

/** hooks: none needed; `refresh()` after routes change, `fromNav(nav)` and `fromStatus(s)`
 * from the telemetry, `fromLocalise(routeId, answer)` from the run panel's localise. */
export function initMap() {
  const state = { map: null, robot: null, plan: null };
  const svg = $("map-svg");
  const layers = {};
  let perPx = 0.05;
  const placesBody = $("places-table").querySelector("tbody");
  const junctionsBody = $("junctions-table").querySelector("tbody");

  function routeOf(routeId) {
    return state.map && state.map.routes.find((r) => r.route_id === routeId);
  }

  // ------------------------------------------------------------------ drawing
  function draw() {
    const map = state.map;
    svg.replaceChildren();
    const f = map && frame(svg, map);
    if (!f) return;
    svg.setAttribute("viewBox", f.viewBox);
    perPx = f.perPx;
    for (const name of ["routes", "plan", "nodes", "robot"]) {
      layers[name] = svgEl("g", { class: `map-layer-${name}` });
      svg.append(layers[name]);
    }
    for (const r of map.routes) {
      layers.routes.append(svgEl("path", { d: svgD(r.path), class: "map-route",
        "stroke-width": LINE_PX * perPx, "data-route-id": r.route_id },
      `${r.name} (${r.length_m.toFixed(1)} m)`));
    }
    for (const n of map.nodes) layers.nodes.append(nodeEl(n));
    drawPlan();
    drawRobot();
  }

  function nodeEl(n) {
    const where = `${n.name}: route ${n.route_id} at ${n.distance_m.toFixed(1)} m`;
    const g = svgEl("g", { class: "map-node-group" });
    const dot = svgEl("circle", {
      cx: n.x_m, cy: -n.y_m, r: perPx * NODE_PX * (n.kind === "junction" ? 1.3 : 1),
      class: `map-node map-${n.kind}` + (n.place_id ? " map-named" : ""), "data-node-id": n.id,
    }, n.kind === "place" ? `${where}. Tap to send the robot here.` : where);
    g.append(dot);
    if (n.kind === "place") {  // a finger-sized target around the dot
      const hit = svgEl("circle", { cx: n.x_m, cy: -n.y_m, r: perPx * HIT_PX, class: "map-hit",
        role: "button", tabindex: "0", "aria-label": `send the robot to ${n.name}`,
        "data-node-id": n.id }, `${where}. Tap to send the robot here.`);
      const target = n.place_id
        ? { name: n.name, route_id: n.route_id, distance_m: n.distance_m, body: { goal_place_id: n.place_id } }
        : { name: n.name, route_id: n.route_id, distance_m: n.distance_m,
          body: { goal: { route_id: n.route_id, distance_m: n.distance_m } } };
      hit.addEventListener("click", () => go(target));
      hit.addEventListener("keydown", (e) => { if (e.key === "Enter") go(target); });
      g.append(hit);
    }
    if (n.place_id) {
      g.append(svgEl("text", { x: n.x_m + perPx * 7, y: -n.y_m - perPx * 7, class: "map-label",
        "font-size": perPx * LABEL_PX }, undefined));
      g.lastChild.textContent = n.name;
    }
    return g;
  }

  function drawPlan() {
    const layer = layers.plan;
    if (!layer) return;
    layer.replaceChildren();
    const plan = state.plan;
    if (!plan) return;
    const current = [];
    plan.legs.forEach((g, i) => {
      const route = routeOf(g.route_id);
      if (!route) return;
      const kind = plan.preview ? "map-preview" : i < plan.leg ? "map-leg-done"
        : i === plan.leg ? "map-leg-current" : "map-leg-next";
      const path = svgEl("path", { d: svgD(pathBetween(route, g.from_m, g.to_m)),
        class: `map-leg ${kind}`, "data-leg": i,
        "stroke-width": perPx * LINE_PX * (kind === "map-leg-current" ? 3 : 2),
        ...(plan.preview ? { "stroke-dasharray": `${perPx * 8} ${perPx * 5}` } : {}) },
      `leg ${i + 1}: ${legWords(g)}`);
      if (kind === "map-leg-current") current.push(path); else layer.append(path);  // it goes on top
    });
    layer.append(...current);
  }

  function drawRobot() {
    const layer = layers.robot;
    if (!layer) return;
    layer.replaceChildren();
    const robot = state.robot;
    const route = robot && routeOf(robot.route_id);
    const p = route && pointAt(route, robot.distance_m);
    if (!p) return;
    const how = robot.stale ? " (last seen)" : (robot.localised ? " (localised here)" : "");
    layer.append(svgEl("circle", { id: "map-robot", cx: p[0], cy: -p[1], r: perPx * ROBOT_PX,
      class: "map-robot" + (robot.stale ? " stale" : ""), "data-route-id": robot.route_id,
      "data-distance-m": robot.distance_m.toFixed(2), "data-x-m": p[0].toFixed(2),
      "data-y-m": p[1].toFixed(2), "data-localised": robot.localised ? "1" : "0",
    }, `robot${how}: route ${robot.route_id} at ${robot.distance_m.toFixed(1)} m`));
  }

  // ------------------------------------------------------------------ telemetry
  /** A navigator step: the robot is `taught_distance_m` along `route_id`. */
  function fromNav(nav) {
    if (!nav || nav.route_id === undefined || nav.route_id === null) return;
    const d = nav.taught_distance_m;
    if (d === undefined || d === null || !isFinite(d)) return;
    const shown = state.robot;
    if (shown && !shown.stale && shown.route_id === nav.route_id && Math.abs(shown.distance_m - d) < 0.02) return;
    state.robot = { route_id: nav.route_id, distance_m: d, stale: false };
    drawRobot();
  }

  /** A localise answer (`POST /api/routes/{id}/localise`, outside runs): the robot is on
   * that route at its `distance_m` until the odometry says it moved. */
  function fromLocalise(routeId, r) {
    if (!r || !r.on_route || !isFinite(r.distance_m)) return;
    state.robot = { route_id: routeId, distance_m: r.distance_m, stale: false, localised: true,
      odom: lastOdom };
    drawRobot();
  }

  /** Outside a run the robot may have moved: the marker says "last seen" (a localised
   * one once the odometry has moved 0.2 m or turned 10°). A run that starts may be a
   * mission's from another page: look for it. */
  let repeating = false;
  let lastOdom = null;
  function fromStatus(s) {
    const robot = s.robot || {};
    if (robot.x_m !== undefined) lastOdom = { x: robot.x_m, y: robot.y_m, th: robot.theta_deg };
    const shown = state.robot;
    if (shown && shown.localised && !shown.odom) shown.odom = lastOdom;  // localised before any pose
    if (shown && !shown.stale && s.mode !== "repeating" && (!shown.localised || moved(shown.odom))) {
      state.robot = { ...shown, stale: true };
      drawRobot();
    }
    if (s.mode === "repeating" && !repeating) resume();
    repeating = s.mode === "repeating";
  }

  function moved(odom) {
    if (!odom || !lastOdom) return false;
    const turned = Math.abs(((((lastOdom.th - odom.th) % 360) + 540) % 360) - 180);
    return Math.hypot(lastOdom.x - odom.x, lastOdom.y - odom.y) > 0.2 || turned > 10;
  }

  // ------------------------------------------------------------------ missions
  let missionId = null;

  function showMission(m) {
    const n = m.plan.length;
    const leg = n ? `, leg ${Math.min(m.leg + 1, n)} of ${n}` : "";
    const legs = m.plan.map(legWords).join("; ");
    const err = m.metrics && m.metrics.goal_error_m !== undefined
      ? `, ${Math.round(m.metrics.goal_error_m * 100)} cm from the goal` : "";
    $("mission-state").textContent = `#${m.mission_id} ${m.state}${leg}, ` +
      `${Math.round(m.progress * 100)} % (${legs})${err}` + (m.stop_reason ? `: ${m.stop_reason}` : "");
    $("mission-state").dataset.state = m.state;
    $("mission-stop").disabled = m.state !== "running";
    state.plan = m.state === "running" ? { legs: m.plan, leg: m.leg, preview: false } : null;
    drawPlan();
    if (m.state !== "running" && $("map-message").dataset.mission === String(m.mission_id)) {
      show("map-message", m.state === "completed" ? "arrived" + err : "mission stopped", m.state !== "completed");
      delete $("map-message").dataset.mission;
    }
  }

  /** Show mission `m` and follow it until it ends (one poll loop per mission). */
  function follow(m) {
    showMission(m);
    if (missionId === m.mission_id) return;
    missionId = m.mission_id;
    if (m.state === "running") setTimeout(() => pollMission(m.mission_id), POLL_MS);
  }

  async function pollMission(id) {
    if (id !== missionId) return;  // another mission is followed now
    try {
      const m = await api("GET", `api/missions/${id}`);
      if (id !== missionId) return;
      showMission(m);
      if (m.state === "running") setTimeout(() => pollMission(id), POLL_MS);
    } catch (error) { show("map-message", error.message, true); }
  }

  /** A mission under way when the page opens (started here before, or elsewhere). */
  async function resume() {
    try {
      const running = (await api("GET", "api/missions")).find((m) => m.state === "running");
      if (running) follow(running);
    } catch (error) { /* the list is a convenience */ }
  }

  const nextPaint = () => new Promise((resolve) => requestAnimationFrame(() => setTimeout(resolve, 0)));

  /** Plan to `target` ({name, route_id, distance_m, body}), show the plan, confirm, go. */
  async function go(target) {
    show("map-message", `planning the way to ${target.name}…`, false);
    let preview;
    try {
      preview = await api("POST", "api/plans", target.body);
    } catch (error) {
      show("map-message", "cannot go there: " + error.message + (error.hint ? " " + error.hint : ""), true);
      return;
    }
    const previous = state.plan;
    state.plan = { legs: preview.plan, leg: 0, preview: true };
    drawPlan();
    await nextPaint();
    const way = preview.plan.length
      ? `${preview.length_m.toFixed(1)} m: ${preview.plan.map(legWords).join("; ")}` +
        (preview.turnarounds ? `, turning round ${preview.turnarounds}×` : "")
      : "it is there already";
    if (!confirm(`Send the robot to ${target.name} (route ${target.route_id} at ` +
        `${target.distance_m.toFixed(1)} m)? The way (dashed on the map): ${way}.`)) {
      state.plan = previous;
      drawPlan();
      show("map-message", "not sent", false);
      return;
    }
    show("map-message", "localising on every route and setting off…", false);
    try {
      const m = await api("POST", "api/missions", target.body);
      show("map-message", `going to ${target.name}`, false);
      $("map-message").dataset.mission = String(m.mission_id);
      follow(m);
    } catch (error) {
      state.plan = previous;
      drawPlan();
      show("map-message", "mission refused: " + error.message + (error.hint ? " " + error.hint : ""), true);
    }
  }

  $("mission-stop").addEventListener("click", async () => {
    if (missionId === null) return;
    try { showMission(await api("POST", `api/missions/${missionId}/stop`)); }
    catch (error) { show("map-message", error.message, true); }
  });

  // ------------------------------------------------------------------ lists
  function button(cls, text, onClick) {
    const b = el("button", { type: "button", class: cls }, text);
    b.addEventListener("click", onClick);
    return b;
  }

  async function remove(path, what) {
    if (!confirm(`Remove ${what}?`)) return;
    try { await api("DELETE", path); await refresh(); }
    catch (error) { show("map-message", error.message, true); }
  }

  function placeRow(p) {
    const tr = el("tr", { "data-place-id": p.id });
    tr.append(el("td", { class: "place-name" }, p.name), el("td", {}, `route ${p.route_id}`),
      el("td", {}, fmt(p.distance_m, 1, " m")));
    const actions = el("td", { class: "actions" });
    actions.append(
      button("place-go", "Go", () => go({ ...p, body: { goal_place_id: p.id } })),
      button("place-delete", "Delete", () => remove(`api/places/${p.id}`, `place ${p.name}`)));
    tr.append(actions);
    return tr;
  }

  function junctionRow(j) {
    const tr = el("tr", { "data-junction-id": j.id });
    tr.append(el("td", {}, `${j.route_a} @ ${fmt(j.distance_a_m, 1, " m")}`),
      el("td", {}, `${j.route_b} @ ${fmt(j.distance_b_m, 1, " m")}`),
      el("td", {}, fmt(j.relative_heading_deg, 0, "°")), el("td", {}, fmt(j.confidence, 2)),
      el("td", {}, j.source));
    const actions = el("td", { class: "actions" });
    actions.append(button("junction-delete", "Remove", () => remove(`api/junctions/${j.id}`, `junction ${j.id} (a wrong one is not found again)`)));
    tr.append(actions);
    return tr;
  }

  // a junction the scan found but the map could not hold: shown with why, joinable anyway
  function rejectedRow(r, i) {
    const tr = el("tr", { class: "rejected", "data-rejected": i });
    tr.append(el("td", {}, `${r.route_a} @ ${fmt(r.distance_a_m, 1, " m")}`),
      el("td", {}, `${r.route_b} @ ${fmt(r.distance_b_m, 1, " m")}`),
      el("td", {}, fmt(r.relative_heading_deg, 0, "°")), el("td", {}, "–"),
      el("td", { class: "why" }, `left out: its ends lie ${fmt(r.residual_m, 1, " m")} apart on the map (at most ${fmt(r.allowed_m, 1, " m")})`));
    const actions = el("td", { class: "actions" });
    actions.append(button("junction-force", "Join anyway", () => joinAnyway(r)));
    tr.append(actions);
    return tr;
  }

  async function joinAnyway(r) {
    const what = `route ${r.route_a} at ${r.distance_a_m.toFixed(1)} m with route ${r.route_b} at ${r.distance_b_m.toFixed(1)} m`;
    if (!confirm(`Join ${what}? The map the other junctions make puts them ${r.residual_m.toFixed(1)} m apart: if this one is right, another junction is wrong (remove that one).`)) return;
    try {
      const j = await api("POST", "api/junctions", {
        route_a: r.route_a, distance_a_m: r.distance_a_m, route_b: r.route_b,
        distance_b_m: r.distance_b_m, relative_heading_deg: r.relative_heading_deg, force: true });
      show("map-message", `joined: junction ${j.id} (${what})`, false);
      await refresh();
    } catch (error) { show("map-message", error.message, true); }
  }

  function empty(cols, text) {
    const tr = el("tr", { class: "empty" });
    tr.append(el("td", { colspan: cols }, text));
    return tr;
  }

  async function refresh() {
    let map, places, junctions;
    try {
      [map, places, junctions] = await Promise.all([
        api("GET", "api/map"), api("GET", "api/places"), api("GET", "api/junctions")]);
    } catch (error) { show("map-message", error.message, true); return; }
    state.map = map;
    draw();
    placesBody.replaceChildren(...(places.length ? places.map(placeRow)
      : [empty(4, "No places yet: name one where the robot stands.")]));
    const rejected = (map.rejected_junctions || []).map(rejectedRow);
    junctionsBody.replaceChildren(...(junctions.length || rejected.length
      ? junctions.map(junctionRow)
      : [empty(6, "No junctions: teach a route that starts on or crosses another.")]), ...rejected);
    $("map-scanning").hidden = !map.scanning;
    if (map.scanning) setTimeout(refresh, 2000);  // the junctions change when the scan ends
  }

  $("place-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    const name = $("place-name").value.trim();
    if (!name) return;
    show("map-message", "localising on every route…", false);
    try {
      const p = await api("POST", "api/places", { name, here: true });
      show("map-message", `${p.name}: route ${p.route_id} at ${p.distance_m.toFixed(1)} m`, false);
      $("place-name").value = "";
      await refresh();
    } catch (error) {
      show("map-message", error.message + (error.hint ? " " + error.hint : ""), true);
    }
  });

  // the map is drawn at the panel's size: redraw when it changes (a phone turned round)
  let width = 0;
  new ResizeObserver(() => {
    const w = Math.round(svg.getBoundingClientRect().width);
    if (w && w !== width) { width = w; draw(); }
  }).observe(svg);

  resume();
  return { state, refresh, fromNav, fromStatus, fromLocalise };
}
