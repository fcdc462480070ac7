// The Routes table (run, rename, delete) and the Reference selection panel (its route
// select and the selection form). Owns no state: the routes are read afresh on every change.
import { api } from "./api.js";
import { $, el, show, shortDate } from "./util.js";

/** hooks: `run(routeId)`, `picked(routeId)` (chosen in the select, or given references),
 * `deleted()` (a route and its runs are gone) and `listed()` (after every reload of the list). */
export function initRoutes(hooks) {
  const select = $("references-route");

  function routeRow(r) {
    const tr = el("tr", { "data-route-id": r.id });
    const thumb = el("td", { class: "thumb-cell" });
    const img = el("img", { src: r.thumbnail_url, alt: "", class: "thumb", loading: "lazy" });
    img.onerror = () => { img.remove(); };
    thumb.append(img);
    const name = r.name + (r.complete ? "" : " (incomplete)");
    tr.append(thumb, el("td", { class: "route-name", title: name }, name),
      el("td", {}, r.length_m.toFixed(1) + " m"),
      el("td", { class: "route-refs" }, r.reference_count === null ? "–" : String(r.reference_count)),
      el("td", { class: "date" }, shortDate(r.created_unix_s)));
    const actions = el("td", { class: "actions" });
    actions.append(
      button("route-run", "Run", () => { show("routes-message", "", false); hooks.run(r.id); }),
      button("route-rename", "Rename", () => rename(r)),
      button("route-delete", "Delete", () => remove(r)),
      el("a", { class: "route-export", href: `api/routes/${r.id}/export.mcap`, download: "" }, "MCAP"));
    tr.append(actions);
    return tr;
  }

  async function rename(r) {
    const name = prompt("New name for route " + r.id, r.name);
    if (!name) return;
    try { await api("PATCH", "api/routes/" + r.id, { name }); await refresh(); }
    catch (error) { show("routes-message", error.message, true); }
  }

  async function remove(r) {
    if (!confirm("Delete route " + r.name + " with its runs, places and junctions?")) return;
    try {
      const gone = await api("DELETE", "api/routes/" + r.id);
      await refresh(); await hooks.deleted();
      const places = (gone && gone.places) || [];
      if (places.length) {
        show("routes-message", `${r.name} deleted with its places ${places.map((p) => p.name).join(", ")}`, false);
      }
    } catch (error) { show("routes-message", error.message, true); }
  }

  /** The first hour: an empty table says what to do first. */
  function emptyRow() {
    const tr = el("tr", { class: "empty" });
    const go = el("a", { href: "#teach-panel", id: "routes-teach-link" }, "Teach panel");
    go.onclick = (event) => {  // on a phone the Teach panel is screens further down
      event.preventDefault();
      const panel = $("teach-panel"), header = $("top").getBoundingClientRect().bottom;
      window.scrollBy(0, panel.getBoundingClientRect().top - header);  // just under the header
      $("teach-name").focus({ preventScroll: true });
    };
    const td = el("td", { colspan: 6 });
    td.append("No routes yet: teach one in the ", go, " (a name, Start teaching, drive with " +
      "W/A/S/D or the stick, Stop teaching).");
    tr.append(td);
    return tr;
  }

  async function refresh() {
    let routes;
    try { routes = await api("GET", "api/routes"); } catch (error) { show("routes-message", error.message, true); return; }
    const rows = routes.length ? routes.map(routeRow) : [emptyRow()];
    $("routes-table").querySelector("tbody").replaceChildren(...rows);
    const previous = select.value;
    select.replaceChildren(...routes.map((r) => el("option", { value: r.id }, `${r.id}: ${r.name}`)));
    if (previous && routes.some((r) => String(r.id) === previous)) select.value = previous;
    hooks.listed();
  }

  /** The route picked in Reference selection, or null. */
  function selected() {
    return select.value ? parseInt(select.value, 10) : null;
  }

  /** Pick a route in Reference selection (as if the operator had). */
  function pick(routeId) { select.value = String(routeId); }

  $("references-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    const routeId = select.value;
    if (!routeId) { show("references-result", "no route selected", true); return; }
    show("references-result", "selecting…", false);
    try {
      const r = await api("POST", `api/routes/${routeId}/references`, {
        max_separation_m: parseFloat($("ref-separation").value),
        max_rotation_deg: parseFloat($("ref-rotation").value),
      });
      show("references-result",
        `${r.count} references, ${(r.bytes / 1024).toFixed(1)} KiB (${(r.bytes_per_km / 1e6).toFixed(2)} MB/km), ${r.sharp_turns} sharp turn${r.sharp_turns === 1 ? "" : "s"} (${r.sharp_references} references in them)`, false);
      await refresh();
      hooks.picked(parseInt(routeId, 10));  // now it has references: say where the robot is on it
    } catch (error) { show("references-result", error.message, true); }
  });
  select.addEventListener("change", () => hooks.picked(parseInt(select.value, 10)));

  return { refresh, selected, pick };
}

function button(cls, text, onClick) {
  const b = el("button", { class: cls, type: "button" }, text);
  b.onclick = onClick;
  return b;
}
