// The Import panel (`#import-form`): upload a recorded drive (ROS 1 bag, MCAP, or a zip of a
// ROS 2 bag folder) to `POST /api/routes/import` with its topics; the new route is listed.
// Owns no state.
import { ApiError } from "./api.js";
import { $, show } from "./util.js";

/** hooks: `imported(routeId)` after a route was made. */
export function initImport(hooks) {
  $("import-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    const file = $("import-file").files[0];
    if (!file) { show("import-result", "choose a recording first", true); return; }
    const params = new URLSearchParams({
      image_topic: $("import-image-topic").value.trim(),
      odom_topic: $("import-odom-topic").value.trim(),
      name: $("import-name").value.trim() || file.name,
      unwarped: $("import-unwarped").checked ? "true" : "false",
      filename: file.name,
    });
    show("import-result", `uploading ${(file.size / 1e6).toFixed(1)} MB…`, false);
    try {
      const response = await fetch("api/routes/import?" + params, {
        method: "POST", headers: { "Content-Type": "application/octet-stream" }, body: file,
      });
      const data = await response.json().catch(() => ({}));
      if (!response.ok) {
        const detail = Array.isArray(data.detail) ? data.detail.map((d) => d.msg).join("; ") : data.detail;
        throw new ApiError(response.status, detail || `HTTP ${response.status}`);
      }
      show("import-result", `route ${data.route_id}: ${data.frames} frames, ${data.length_m.toFixed(2)} m (${data.format})`, false);
      await hooks.imported(data.route_id);
    } catch (error) { show("import-result", "import refused: " + error.message, true); }
  });
}
