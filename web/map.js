// The Map panel: the network of routes (an SVG of the taught paths, junctions and places),
// the places and junctions listed with delete buttons, and "Name a place here". Owns no
// state: the map is read afresh on every change. Missions are not run from here yet.
import { api } from "./api.js";
import { $, el, fmt, show } from "./util.js";

const SVG = "http://www.w3.org/2000/svg";

function svgEl(tag, attrs) {
  const node = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  return node;
}

/** The network drawn in `svg`: x to the right, y up (the taught odometry frame). */
function draw(svg, map) {
  const points = map.routes.flatMap((r) => r.path).concat(map.nodes.map((n) => [n.x_m, n.y_m]));
  svg.replaceChildren();
  if (!points.length) return;
  const xs = points.map((p) => p[0]), ys = points.map((p) => p[1]);
  const pad = 3;
  const x0 = Math.min(...xs) - pad, y0 = Math.min(...ys) - pad;
  const w = Math.max(...xs) + pad - x0, h = Math.max(...ys) + pad - y0;
  svg.setAttribute("viewBox", `${x0} ${-(y0 + h)} ${w} ${h}`);
  const stroke = Math.max(w, h) / 150;
  for (const r of map.routes) {
    const d = r.path.map((p, i) => `${i ? "L" : "M"}${p[0]} ${-p[1]}`).join(" ");
    const line = svgEl("path", { d, class: "map-route", "stroke-width": stroke, "data-route-id": r.route_id });
    line.append(svgEl("title", {}));
    line.firstChild.textContent = `${r.name} (${r.length_m.toFixed(1)} m)`;
    svg.append(line);
  }
  for (const n of map.nodes) {
    const dot = svgEl("circle", {
      cx: n.x_m, cy: -n.y_m, r: stroke * (n.kind === "junction" ? 2.5 : 1.8),
      class: `map-node map-${n.kind}` + (n.place_id ? " map-named" : ""), "data-node-id": n.id,
    });
    dot.append(svgEl("title", {}));
    dot.firstChild.textContent = `${n.name}: route ${n.route_id} at ${n.distance_m.toFixed(1)} m`;
    svg.append(dot);
  }
}

export function initMap() {
  const placesBody = $("places-table").querySelector("tbody");
  const junctionsBody = $("junctions-table").querySelector("tbody");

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
    actions.append(button("place-go", "Go", () => go(p)),
      button("place-delete", "Delete", () => remove(`api/places/${p.id}`, `place ${p.name}`)));
    tr.append(actions);
    return tr;
  }

  // ------------------------------------------------------------------ missions
  let missionId = null;

  function showMission(m) {
    const leg = m.plan.length ? ` leg ${Math.min(m.leg + 1, m.plan.length)}/${m.plan.length}` : "";
    const legs = m.plan.map((g) => `${g.direction === "reverse" ? "↩" : "→"} route ${g.route_id}`).join(", ");
    const err = m.metrics && m.metrics.goal_error_m !== undefined
      ? `, ${Math.round(m.metrics.goal_error_m * 100)} cm from the goal` : "";
    $("mission-state").textContent = `#${m.mission_id} ${m.state}${leg}, ` +
      `${Math.round(m.progress * 100)} % (${legs})${err}` + (m.stop_reason ? `: ${m.stop_reason}` : "");
    $("mission-state").dataset.state = m.state;
    $("mission-stop").disabled = m.state !== "running";
  }

  async function pollMission() {
    if (missionId === null) return;
    try {
      const m = await api("GET", `api/missions/${missionId}`);
      showMission(m);
      if (m.state === "running") setTimeout(pollMission, 1000);
    } catch (error) { show("map-message", error.message, true); }
  }

  async function go(p) {
    if (!confirm(`Send the robot to ${p.name} (route ${p.route_id} at ${p.distance_m.toFixed(1)} m)?`)) return;
    show("map-message", "localising on every route and planning…", false);
    try {
      const m = await api("POST", "api/missions", { goal_place_id: p.id });
      missionId = m.mission_id;
      show("map-message", `going to ${p.name}`, false);
      showMission(m);
      pollMission();
    } catch (error) {
      show("map-message", "mission refused: " + error.message + (error.hint ? " " + error.hint : ""), true);
    }
  }

  $("mission-stop").addEventListener("click", async () => {
    if (missionId === null) return;
    try { showMission(await api("POST", `api/missions/${missionId}/stop`)); }
    catch (error) { show("map-message", error.message, true); }
  });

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
    draw($("map-svg"), map);
    placesBody.replaceChildren(...(places.length ? places.map(placeRow)
      : [empty(4, "No places yet: name one where the robot stands.")]));
    junctionsBody.replaceChildren(...(junctions.length ? junctions.map(junctionRow)
      : [empty(6, "No junctions: teach a route that starts on or crosses another.")]));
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

  return { refresh };
}
