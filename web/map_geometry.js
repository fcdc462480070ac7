// Pure geometry of the Map panel: a distance along a route (m, the axis of places, plans and
// a run's `taught_distance_m`) onto the map's frame, using a `GET /api/map` route's `path`
// ([x_m, y_m] points) and `distances_m` (the distance of each point). The Python twin is
// `core.network.path_between`. Owns no state.

/** [x_m, y_m] of `d` (m, clamped to the route) along `route`, linearly interpolated. */
export function pointAt(route, d) {
  const ds = route.distances_m, pts = route.path;
  if (!pts.length) return null;
  if (d <= ds[0]) return pts[0].slice();
  const last = ds.length - 1;
  if (d >= ds[last]) return pts[last].slice();
  let i = 1;
  while (ds[i] < d) i++;
  const span = ds[i] - ds[i - 1];
  const t = span > 0 ? (d - ds[i - 1]) / span : 0;
  return [pts[i - 1][0] + t * (pts[i][0] - pts[i - 1][0]), pts[i - 1][1] + t * (pts[i][1] - pts[i - 1][1])];
}

/** The stretch of `route` from `from` to `to` (m): both ends interpolated, the points in
 * between kept, in the order of travel (reversed when `to` < `from`). */
export function pathBetween(route, from, to) {
  const lo = Math.min(from, to), hi = Math.max(from, to);
  const inside = route.path.filter((_, i) => route.distances_m[i] > lo && route.distances_m[i] < hi);
  const out = [pointAt(route, lo), ...inside, pointAt(route, hi)];
  return to >= from ? out : out.reverse();
}

/** An SVG path `d` of [x_m, y_m] points, y up (the SVG's y is flipped). */
export function svgD(points) {
  return points.map((p, i) => `${i ? "L" : "M"}${p[0]} ${-p[1]}`).join(" ");
}
