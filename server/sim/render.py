"""The simulator's panoramic camera: a pure-numpy 2.5-D ray caster plus a donut camera model.

Per frame (see `../shared/notes/simulator.md` section 2 for the design):

1. one 2-D ray per panorama column (bearing b clockwise from ahead, DESIGN section 2) is
   intersected with every nearby wall at once; the K nearest hits per column are kept;
2. each pixel takes the nearest wall whose vertical extent covers its elevation, else the
   ground (below the horizon) or the sky and far skyline (above);
3. textures come from one flat gather in the mip-levelled atlas (`server.sim.textures`);
4. lighting comes from maps baked once per condition: a ground sun-visibility map (cast
   shadows of walls, trees, posts rasterised with `cv2.fillPoly`/`cv2.ellipse`) and per-wall
   shadow heights; ambient + Lambert sun;
5. billboards (trees, props, pedestrians, shoppers) are alpha-tested and depth-tested against
   the background, nearest wins, edges alpha-blended;
6. the camera: metering -> auto-gain with a first-order lag (tau 1.2 s), saturation, a
   contrast tone curve that clips, then (raw frames only) the warp into the 640 x 480 donut
   through the camera file model (the exact inverse of `core.camera.CameraModel`'s unwarp),
   a little mirror wobble, sensor noise that grows with gain, and a real JPEG round trip.
7. indoors (`World.roofs`, `server.sim.lab`): near an interior its walls and furniture are
   drawn too (more hits kept per column, since a ray through its door meets lintels and
   furniture first), a ray that rises above every wall under a roof meets the ceiling
   (`server.sim.ceiling`), and floors, interior walls and ceilings are lit by the world's
   lamps instead of the sun and the sky; far from it a lamp-lit stand-in fills the doorway.
8. optional realism (raw frames only, all off by default): the camera tilted by the
   terrain under the robot (`server.sim.terrain`), vibration, motion blur and rolling
   shutter (`server.sim.camera_motion`, before the donut warp), exposure and white-balance
   drift, lens flare and mirror defects (`server.sim.camera_optics`).

`render_panorama` returns the ideal (noise-free, instantly exposed) panorama in the camera
model's unwarp geometry; `render_raw` returns the raw donut frame the navigator sees.

Deviations: tree shadows fall on the ground only (not on walls); pedestrians cast no shadow;
billboards are lit by the sun visibility at their foot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from core.camera import CameraModel
from core.types import Pose2D
from server.sim.camera_motion import MotionEffects, MotionWarp
from server.sim.camera_optics import Optics, OpticsEffects
from server.sim.ceiling import ceiling_hits
from server.sim.clouds import CloudShadows
from server.sim.conditions import Condition, condition
from server.sim.lab import INTERIOR_RANGE_M
from server.sim.occluders import Occluders, Pedestrian, market_stalls
from server.sim.terrain import FLAT, Terrain
from server.sim.textures import SPRITE, TILE, mirror_index
from server.sim.world import Walls, World, point_segment_distances

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]

SHADOW_RES_M = 0.25  # = the world's ground raster, so one look-up serves both
GROUND_TILE_M = 2.56  # one ground texture tile (m): 1 cm texels


@dataclass(frozen=True, slots=True)
class RenderOptions:
    """Renderer settings.

    Attributes
    ----------
    camera_height_m : optical centre above ground (m); the paper's optic sat ~1.3 m high.
    raw_width_px : panorama columns rendered for the donut (the donut warp resamples them).
    raw_rows_per_deg : panorama rows per degree of elevation rendered for the donut.
    margin_deg : elevation rendered beyond the camera model's range on each side (deg).
    raw_shape : (height, width) of the raw frame (px).
    wall_range_m, billboard_range_m : culling distances (m).
    k_hits : nearest wall hits kept per column (`k_hits_indoor` near an interior, where
        lintels and the furniture of a room stand in front of its walls).
    gain_tau_s : auto-gain time constant (s).
    jpeg_quality : JPEG round-trip quality (None: no JPEG).
    wobble_px : mirror-centre wobble amplitude (px).
    noise : add sensor noise to raw frames.
    robot_shadow : the robot's body and camera mast cast a shadow on the ground.
    motion : vibration, motion blur, rolling shutter (`server.sim.camera_motion`; off).
    optics : exposure and white-balance drift, flare, mirror defects
        (`server.sim.camera_optics`; off).
    clouds : clouds passing the sun during a run (`server.sim.clouds`; off).
    """

    camera_height_m: float = 1.3
    raw_width_px: int = 540
    raw_rows_per_deg: float = 1.4
    margin_deg: float = 4.0
    raw_shape: tuple[int, int] = (480, 640)
    wall_range_m: float = 220.0
    billboard_range_m: float = 90.0
    k_hits: int = 4
    k_hits_indoor: int = 12
    gain_tau_s: float = 1.2
    jpeg_quality: int | None = 80
    wobble_px: float = 0.5
    noise: bool = True
    robot_shadow: bool = True
    motion: MotionEffects = field(default_factory=MotionEffects)
    optics: OpticsEffects = field(default_factory=OpticsEffects)
    clouds: CloudShadows = field(default_factory=CloudShadows)


@dataclass(frozen=True, slots=True, eq=False)
class _Geometry:
    """Panorama sampling: columns (bearings) and rows (elevations)."""

    width: int
    height: int
    el_top_deg: float
    el_bot_deg: float
    cos_b: F64
    sin_b: F64
    tan_el: F32
    ground_t: F32  # (H,) ground distance per row, inf above the horizon
    ground_fp: F32  # (H,) ground footprint per pixel (m)
    below: NDArray[np.bool_]

    @staticmethod
    def make(
        width: int, height: int, el_top_deg: float, el_bot_deg: float, cam_h: float
    ) -> _Geometry:
        c = np.arange(width, dtype=np.float64)
        b = np.deg2rad((c + 0.5) * 360.0 / width - 180.0)
        r = np.arange(height, dtype=np.float64)
        el = np.deg2rad(el_top_deg - (r + 0.5) * (el_top_deg - el_bot_deg) / height)
        tan_el = np.tan(el)
        below = tan_el < -1e-6
        with np.errstate(divide="ignore"):
            gt = np.where(below, cam_h / -np.minimum(tan_el, -1e-6), np.inf)
        d_az = 2 * math.pi / width
        d_el = math.radians(el_top_deg - el_bot_deg) / height
        with np.errstate(invalid="ignore"):
            radial = gt * d_el / np.maximum(np.abs(np.sin(el)), 1e-3)
            fp = np.sqrt(gt * d_az * np.maximum(radial, gt * d_az))
        return _Geometry(
            width,
            height,
            el_top_deg,
            el_bot_deg,
            np.cos(b),
            np.sin(b),
            tan_el.astype(np.float32),
            gt.astype(np.float32),
            np.where(below, fp, np.inf).astype(np.float32),
            below,
        )


@dataclass(eq=False)
class _Lighting:
    """Maps baked for one condition."""

    vis: U8  # ground sun visibility (0..255), shadow-map grid
    origin: tuple[float, float]
    wall_lambert: F64  # (S,) cos(el) * max(0, n . s) for the normal side
    wall_sh_off: NDArray[np.int64]  # (S,) offset into wall_sh
    wall_sh_n: NDArray[np.int64]  # (S,) samples per wall
    wall_sh: F32  # flat shadow heights (m) at 0.5 m along each wall
    bill_vis: F32  # (B,) visibility at each static billboard's foot


@dataclass(frozen=True, eq=False)
class _GeomCache:
    hb: int  # first row below the horizon
    sky_flat: F32  # (hb * Ws, 4) sky rows by world azimuth (B, G, R, 0)
    sky_width: int
    ground_lvl_off: NDArray[np.int32]  # (H - hb, 1) mip-level offsets into the atlas


@dataclass(eq=False)
class _Surfaces:
    """What each pixel of a frame sees before shading, (H, W) each.

    tex : flat index into the opaque atlas; direct, ambient, lamp : direct-sun, ambient and
    indoor-lamp factors; depth : distance along the ray (m, inf = sky); wall : which of the
    K nearest wall hits of its column covers the pixel (-1: none; `CEILING`: a ceiling).
    """

    tex: NDArray[np.int32]
    direct: F32
    ambient: F32
    depth: F32
    wall: NDArray[np.int8]
    lamp: F32

    @staticmethod
    def empty(height: int, width: int) -> _Surfaces:
        shape = (height, width)
        return _Surfaces(
            np.zeros(shape, np.int32),
            np.zeros(shape, np.float32),
            np.ones(shape, np.float32),
            np.full(shape, np.inf, np.float32),
            np.full(shape, -1, np.int8),
            np.zeros(shape, np.float32),
        )


CEILING = 127  # `_Surfaces.wall` of a pixel that sees a ceiling


@dataclass(frozen=True, eq=False)
class _WallHits:
    """The K nearest wall hits of every column ray, nearest first, (K, W) each: `t` the
    distance along the ray (m, inf = no hit), `s` the position along the wall (0..1),
    `wall` the wall ids."""

    t: F32
    s: F32
    wall: NDArray[np.int64]


def _mirror_bits(q: NDArray[np.int32]) -> NDArray[np.int32]:
    """Mirror tiling of texel coordinates into [0, TILE) with bit operations (TILE = 2**k)."""
    m = q & (2 * TILE - 1)
    return np.asarray(m ^ ((m >> TILE.bit_length() - 1) * (2 * TILE - 1)), np.int32)


@dataclass(eq=False)
class _GainState:
    gain: float | None = None
    t_s: float = 0.0


@dataclass(eq=False)
class Renderer:
    """Renders panoramas and raw donut frames of a world under one lighting condition.

    Parameters
    ----------
    world : the world.
    camera_model : camera file model (`core.camera.CameraModel`); its unwarp size and
        elevation range define `render_panorama`'s geometry, its mirror the donut.
    condition : a `Condition` or a condition name (``HH:MM-sky``).
    seed : noise seed (images are a pure function of seed, pose, time and frame history).
    occluders : pedestrians and the market (default: none, as at teaching).
    options : `RenderOptions`.
    terrain : the ground's height field: raw frames are seen by a camera tilted with the
        robot standing at the pose (None: flat ground).

    Not thread-safe (auto-gain state and caches): share one renderer through `SimCamera`,
    which serialises reads, or give each thread its own.
    """

    world: World
    camera_model: CameraModel
    condition: Condition | str
    seed: int = field(default=0, kw_only=True)
    occluders: Occluders = field(default_factory=Occluders, kw_only=True)
    options: RenderOptions = field(default_factory=RenderOptions, kw_only=True)
    terrain: Terrain | None = field(default=None, kw_only=True)

    def __post_init__(self) -> None:
        if isinstance(self.condition, str):
            self.condition = condition(self.condition)
        if not isinstance(self.camera_model, CameraModel):
            raise TypeError(
                f"camera_model must be a CameraModel, got {type(self.camera_model).__name__}"
            )
        cond = self.condition
        o = self.options
        walls = self.world.walls
        shoppers: tuple[Pedestrian, ...] = ()
        if self.occluders.market:
            stall_walls, shoppers = market_stalls(self.world, seed=self.occluders.market_seed)
            walls = walls.concat(stall_walls)
        self._walls: Walls = walls
        self._people = Occluders(self.occluders.pedestrians + tuple(shoppers))
        self._wall_len = walls.length
        self._wall_normal = walls.normal
        self._atlas = self.world.atlas
        at = self._atlas
        self._opq = at.opaque.reshape(-1, 4)  # views shared by every renderer of the atlas
        self._opq32 = at.opaque32
        self._spr32 = at.sprites32
        self._opq_shape = at.opaque.shape[1:3]
        self._spr = at.sprites.reshape(-1, 4)
        self._spr_shape = at.sprites.shape[1:3]
        ox, oy = zip(*(at.opaque_origin(int(m)) for m in range(len(at.opaque_index))), strict=True)
        self._opq_x0 = np.asarray(ox, np.int64)
        self._opq_y0 = np.asarray(oy, np.int64)
        sx, sy = zip(*(at.sprite_origin(int(m)) for m in range(len(at.sprite_index))), strict=True)
        self._spr_x0 = np.asarray(sx, np.int64)
        self._spr_y0 = np.asarray(sy, np.int64)
        surf_mat = np.asarray(
            [at.opaque_index[n] for n in ("grass", "gravel", "path", "paving", "floor")], np.int64
        )
        self._ground_base = (
            self._opq_y0[surf_mat] * self._opq_shape[1] + self._opq_x0[surf_mat]
        ).astype(np.int32)
        self._ground_origin = (
            np.float32(self.world.ground_origin[0]),
            np.float32(self.world.ground_origin[1]),
        )
        self._ground_res = self.world.ground_res
        self._ground_shape = self.world.ground.shape
        self._sprite_meta = _sprite_meta(at.sprites)
        self._person_sprites = np.asarray(
            [at.sprite_index[f"person{i}_{f}"] for i in range(8) for f in (0, 1)], np.int64
        )
        self._sun_dir = np.array([math.cos(cond.sun_azimuth), math.sin(cond.sun_azimuth)])
        self._sun = np.asarray(cond.sun_bgr, np.float32)
        self._amb = np.asarray(cond.ambient_bgr, np.float32)
        # (2, 4) light matrix: [ambient factor, direct factor] @ -> (B, G, R, 0) per 255 of albedo
        self._light_m = (
            np.stack([np.append(self._amb, 0), np.append(self._sun, 0)]) / 255.0
        ).astype(np.float32)
        self._light_now = self._light_m  # at the time being rendered (`CloudShadows`)
        # indoors (`World.roofs`): a third light, the lamps, the same in every weather
        self._roofs = self.world.roofs
        self._lamp_m = np.append(np.asarray(self.world.lamp_bgr, np.float32), 0)[None] / 255.0
        self._near_interior = False  # is the frame being rendered near a roofed interior
        self._lamp_lit = False  # does any pixel of it take lamp light
        self._light = self._bake_lighting()
        # the robot's own shadow: camera mast up to the camera, a 0.5 m tall 0.6 m body
        self._robot_shadow: tuple[float, float, float] | None = None
        if o.robot_shadow and cond.casts_shadows:
            cot = 1.0 / math.tan(cond.sun_elevation)
            self._robot_shadow = (min(o.camera_height_m * cot, 40.0), min(0.5 * cot, 20.0), 0.3)
        cm = self.camera_model
        lo, hi = cm.elevation_deg
        self._pano_geom = _Geometry.make(cm.width_px, cm.height_px, hi, lo, o.camera_height_m)
        top, bot = hi + o.margin_deg, lo - o.margin_deg
        rows = max(8, round((top - bot) * o.raw_rows_per_deg))
        self._raw_geom = _Geometry.make(o.raw_width_px, rows, top, bot, o.camera_height_m)
        self._sky_cache: dict[int, tuple[F32, F32]] = {}
        self._geom_caches: dict[int, _GeomCache] = {}
        vis = self._light.vis
        self._ground_cells = (
            (self.world.ground.astype(np.uint16) << 8) | vis.astype(np.uint16)
        ).ravel()
        self._lut = self._tone_lut()
        self._gain = _GainState()
        self._donut = _DonutWarp(cm, self._raw_geom, o.raw_shape)
        self._noise_cache: dict[int, tuple[U8, U8]] = {}
        self._meter_w = self._metering_weights(self._raw_geom)
        self._meter_w_pano = self._metering_weights(self._pano_geom)
        rg = self._raw_geom
        self._motion = MotionWarp(
            o.motion,
            cm,
            width=rg.width,
            height=rg.height,
            el_top_deg=rg.el_top_deg,
            el_bot_deg=rg.el_bot_deg,
            raw_height_px=o.raw_shape[0],
            camera_height_m=o.camera_height_m,
            seed=self.seed,
        )
        self._optics = Optics(o.optics, cm, self._donut.roi, seed=self.seed)

    # ------------------------------------------------------------------ public API

    @property
    def cond(self) -> Condition:
        """The lighting condition (resolved)."""
        assert isinstance(self.condition, Condition)
        return self.condition

    def reset_exposure(self) -> None:
        """Forget the auto-gain history (the next raw frame is exposed instantly) and the
        camera's motion (the next raw frame is taken at rest)."""
        self._gain = _GainState()
        self._motion.reset()

    def render_panorama(self, pose: Pose2D, t_s: float = 0.0, *, grey: bool = False) -> U8:
        """The ideal panorama at `pose` and time `t_s` in the camera model's unwarp geometry.

        Noise-free and exposed instantly (no auto-gain lag, no donut round trip).

        Returns
        -------
        (H, W, 3) uint8 BGR, or (H, W) uint8 grey with `grey=True`; H, W = the camera
        model's `height_px`, `width_px`.
        """
        lin = self._render_linear(pose, t_s, self._pano_geom)
        gain = self._target_gain(lin, self._meter_w_pano)
        img = self._tone(lin, gain)
        return np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), np.uint8) if grey else img

    def render_raw(self, pose: Pose2D, t_s: float = 0.0) -> U8:
        """The raw `(480, 640, 3)` uint8 BGR donut frame at `pose`, time `t_s`.

        Stateful only through the auto-gain (first-order lag in `t_s`; a frame earlier than
        the previous one, or the first, is exposed instantly) and, with motion effects, the
        previous frame's pose (the camera's speed).
        """
        o = self.options
        lin = self._render_linear(pose, t_s, self._raw_geom)
        target = self._target_gain(lin, self._meter_w)
        g = self._gain
        if g.gain is None or t_s < g.t_s:
            gain = target
        else:
            alpha = 1.0 - math.exp(-(t_s - g.t_s) / max(o.gain_tau_s, 1e-6))
            gain = math.exp(math.log(g.gain) + alpha * (math.log(target) - math.log(g.gain)))
        self._gain = _GainState(gain, t_s)
        optics = self._optics
        pano = self._tone(lin, gain * optics.exposure_factor(t_s), optics.white_balance(t_s))
        if self.terrain is not None or self._motion.active:
            terrain = self.terrain
            attitude = FLAT if terrain is None else terrain.attitude(pose)
            rough = 0.0 if terrain is None else terrain.rough_at(pose.x_m, pose.y_m)
            pano = self._motion.apply(pano, pose, t_s, attitude, rough)
        rng = np.random.default_rng([self.seed & 0xFFFFFFFF, _time_key(t_s)])
        wobble = self._wobble(t_s)
        roi = self._donut.warp_roi(pano, wobble)  # the donut's bounding box (8-px aligned)
        if o.optics != _NO_OPTICS:
            roi = optics.apply(roi, *self._sun_in_view(lin, pose))
        if o.noise:
            sigma = self.cond.noise_dn * (0.6 + 0.4 * math.sqrt(max(gain, 0.0)) * 1.6)
            roi = self._add_noise(roi, sigma, rng)
        if o.jpeg_quality is not None:  # JPEG blocks stay on the full frame's 8 x 8 grid
            ok, buf = cv2.imencode(".jpg", roi, [cv2.IMWRITE_JPEG_QUALITY, int(o.jpeg_quality)])
            decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
            if decoded is not None:
                roi = np.asarray(decoded, np.uint8)
        return self._donut.place(roi)

    def _sun_in_view(self, lin: F32, pose: Pose2D) -> tuple[tuple[float, float] | None, float]:
        """Raw-frame position of the sun (None when out of the mirror's view or not
        shining) and the fraction of its disc not hidden, from a raw-geometry render."""
        cond = self.cond
        if not cond.casts_shadows or not self.options.optics.lens_flare:
            return None, 0.0
        bearing = math.degrees(pose.theta_rad - cond.sun_azimuth)
        bearing = (bearing + 180.0) % 360.0 - 180.0
        elevation = math.degrees(cond.sun_elevation)
        px = self._optics.sun_raw_px(bearing, elevation)
        if px is None:
            return None, 0.0
        g = self._raw_geom
        col = round((bearing + 180.0) * g.width / 360.0 - 0.5)
        row = round((g.el_top_deg - elevation) * g.height / (g.el_top_deg - g.el_bot_deg) - 0.5)
        rows = slice(max(0, row - 2), min(g.height, row + 3))
        cols = np.arange(col - 2, col + 3) % g.width
        lum = lin[rows][:, cols, :3].mean(axis=2)
        return px, min(1.0, float((lum > 20.0).sum()) / 3.0)

    def sun_visibility(self, x_m: float, y_m: float) -> float:
        """Fraction of the direct sun reaching the ground at a point (0 shadow .. 1 sunlit).

        1 everywhere when the condition casts no shadows (overcast, sun set).
        """
        if not self.cond.casts_shadows:
            return 1.0
        return float(self._vis_at(self._light, np.array([[x_m, y_m]], np.float64))[0])

    @property
    def gain(self) -> float | None:
        """Current auto-gain (None before the first raw frame)."""
        return self._gain.gain

    # ------------------------------------------------------------------ baking

    def _bake_lighting(self) -> _Lighting:
        """The light maps of this condition: ground sun visibility (cast shadows), per-wall
        Lambert factors and shadow heights, and the visibility at each billboard's foot."""
        cond = self.cond
        world = self.world
        walls = self._walls
        x0, y0, _x1, _y1 = world.bounds
        ny, nx = world.ground.shape
        occl = np.zeros((ny, nx), np.float32)
        s = self._sun_dir
        el = cond.sun_elevation
        n = self._wall_normal
        s_count = walls.count
        lam = np.maximum(0.0, n @ s) * math.cos(max(el, 0.0)) if s_count else np.zeros(0)
        lam = np.where(walls.indoor, 0.0, lam)  # no sun indoors
        sh_n = (
            np.maximum(1, np.ceil(self._wall_len / 0.5).astype(np.int64))
            if s_count
            else np.zeros(0, np.int64)
        )
        sh_off = np.concatenate([[0], np.cumsum(sh_n)[:-1]]).astype(np.int64) if s_count else sh_n
        sh = np.full(int(sh_n.sum()), 1e3, np.float32)
        bills = world.billboards
        if cond.casts_shadows:
            self._draw_billboard_shadows(occl, (x0, y0))  # partial occlusion, drawn first
            self._draw_wall_shadows(occl, (x0, y0))
            soft = max(cond.shadow_softness_m / SHADOW_RES_M, 0.3)
            occl = np.asarray(cv2.GaussianBlur(occl, (0, 0), soft), np.float32)
            self._wall_shadow_heights(sh, lam, sh_off, sh_n)
            lam_side = np.where(walls.double_sided, np.abs(n @ s) * math.cos(el), lam)
        else:
            lam_side = np.zeros(s_count)
            sh[:] = 1e3
        vis = np.clip((1.0 - occl) * 255.0, 0, 255).astype(np.uint8)
        lighting = _Lighting(
            vis, (x0, y0), lam_side, sh_off, sh_n, sh, np.ones(bills.count, np.float32)
        )
        lighting.bill_vis = self._vis_at(lighting, bills.pos)
        return lighting

    def _draw_billboard_shadows(self, occl: F32, origin: tuple[float, float]) -> None:
        """Rasterise into `occl` the shadows of trees (crown ellipse, 0.8; trunk) and of
        posts and props (a line, 0.9)."""
        bills = self.world.billboards
        s = self._sun_dir
        el = self.cond.sun_elevation
        shift = -s / max(math.tan(el), 1e-3)  # ground offset per metre of height
        for k in range(bills.count):
            p = bills.pos[k]
            cz, cr = bills.crown[k]
            if cr > 0:
                c = p + shift * cz
                ax_along = cr / max(math.sin(el), 0.05)
                ang = math.degrees(math.atan2(s[1], s[0]))
                cc = _shadow_px(c[None], origin)[0]
                cv2.ellipse(
                    occl,
                    (int(cc[0]), int(cc[1])),
                    (int(cr / SHADOW_RES_M * 16), int(min(ax_along, 60) / SHADOW_RES_M * 16)),
                    ang + 90.0,
                    0,
                    360,
                    0.8,
                    -1,
                    cv2.LINE_AA,
                    4,
                )
                end = p + shift * cz * 0.7
                width = 0.25
            else:
                end = p + shift * bills.height[k]
                width = max(0.12, min(bills.radius[k], 0.6))
            pts = _shadow_px(np.stack([p, end]), origin)
            cv2.line(
                occl,
                tuple(int(v) for v in pts[0]),
                tuple(int(v) for v in pts[1]),
                0.9,
                max(1, round(width / SHADOW_RES_M)),
                cv2.LINE_AA,
                4,
            )

    def _draw_wall_shadows(self, occl: F32, origin: tuple[float, float]) -> None:
        """Rasterise into `occl` every wall's full shadow quad (length capped at 300 m)."""
        walls = self._walls
        s = self._sun_dir
        length = np.minimum(walls.height / max(math.tan(self.cond.sun_elevation), 1e-3), 300.0)
        for k in np.flatnonzero(~walls.indoor):  # the building's own walls shade indoors
            a, b = walls.a[k], walls.b[k]
            d = -s * length[k]
            quad = _shadow_px(np.stack([a, b, b + d, a + d]), origin)
            cv2.fillPoly(occl, [quad], 1.0, cv2.LINE_AA, 4)

    def _wall_shadow_heights(
        self, sh: F32, lam: F64, sh_off: NDArray[np.int64], sh_n: NDArray[np.int64]
    ) -> None:
        """Fill `sh` with the height (m) up to which other walls shade each lit wall, sampled
        every 0.5 m along it (wall k's samples are `sh[sh_off[k] : sh_off[k] + sh_n[k]]`)."""
        walls = self._walls
        n = self._wall_normal
        s = self._sun_dir
        tan_el = math.tan(self.cond.sun_elevation)
        lit = np.nonzero((lam > 0) | walls.double_sided)[0]
        casters = np.flatnonzero(~walls.indoor)  # an interior shades nothing outside
        for k in lit:
            m = int(sh_n[k])
            f = (np.arange(m) + 0.5) / m
            side = 1.0 if lam[k] > 0 else -1.0
            q = walls.a[k] + f[:, None] * (walls.b[k] - walls.a[k]) + side * n[k] * 0.02
            tt = _rays_from_points(q, s, walls.a[casters], walls.b[casters])  # (m, C)
            tt[:, casters == k] = np.inf
            hgt = walls.height[casters][None, :] - tt * tan_el
            shade = np.where(np.isfinite(tt), hgt, -1.0).max(axis=1)
            sh[sh_off[k] : sh_off[k] + m] = np.maximum(shade, 0.0).astype(np.float32)

    def _vis_at(self, light: _Lighting, pos: F64) -> F32:
        if pos.shape[0] == 0:
            return np.zeros(0, np.float32)
        i = np.floor((pos[:, 0] - light.origin[0]) / SHADOW_RES_M).astype(np.int64)
        j = np.floor((pos[:, 1] - light.origin[1]) / SHADOW_RES_M).astype(np.int64)
        ny, nx = light.vis.shape
        ok = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        out = np.ones(pos.shape[0], np.float32)
        out[ok] = light.vis[j[ok], i[ok]] / 255.0
        return out

    def _sky(self, geom: _Geometry) -> tuple[F32, F32]:
        """(H, Ws, 3) linear sky + skyline radiance indexed by world azimuth, and (H, Ws) depth."""
        key = id(geom)
        if key in self._sky_cache:
            return self._sky_cache[key]
        cond = self.cond
        ws = geom.width * 4
        az = (np.arange(ws) + 0.5) * 2 * np.pi / ws
        el = np.arctan(geom.tan_el.astype(np.float64))
        h = np.clip(el / math.radians(60), 0, 1) ** 0.6
        zen = np.asarray(cond.sky_zenith_bgr)
        hor = np.asarray(cond.sky_horizon_bgr)
        base = hor[None, :] * (1 - h[:, None]) + zen[None, :] * h[:, None]  # (H, 3)
        sky = np.repeat(base[:, None, :], ws, axis=1)
        cos_g = np.cos(el)[:, None] * math.cos(cond.sun_elevation) * np.cos(
            az[None, :] - cond.sun_azimuth
        ) + np.sin(el)[:, None] * math.sin(cond.sun_elevation)
        ang = np.arccos(np.clip(cos_g, -1, 1))
        warm = np.array([0.6, 0.85, 1.1])
        glow = cond.sun_glow * (0.9 * np.exp(-ang / 0.12) + 0.25 * np.exp(-ang / 0.6))
        sky = sky + glow[..., None] * warm[None, None, :] * max(
            0.15, math.sin(max(cond.sun_elevation, 0.0)) + 0.3
        )
        if cond.casts_shadows:
            disc = ang < math.radians(0.8)
            sky[disc] = 40.0
        if cond.cloud_cover > 0:
            rng = np.random.default_rng([self.world.seed, 0xC10D])
            small = rng.random((12, 96)).astype(np.float32)
            cl = cv2.resize(small, (ws, geom.height * 2), interpolation=cv2.INTER_CUBIC)
            cl = cl[: geom.height]
            fine = cv2.resize(
                rng.random((24, 240)).astype(np.float32),
                (ws, geom.height),
                interpolation=cv2.INTER_CUBIC,
            )
            cl = np.clip(0.7 * cl + 0.3 * fine, 0, 1)
            thresh = 1.0 - cond.cloud_cover
            cover = np.clip((cl - thresh) / 0.25, 0, 1) * (el[:, None] > -0.02)
            grey = np.mean(hor) * (0.75 + 0.35 * cl)
            sky = sky * (1 - cover[..., None]) + grey[..., None] * cover[..., None]
        depth = np.full((geom.height, ws), np.inf, np.float32)
        # far skyline (at infinity): hills and towers, textured, hazed towards the horizon colour
        k = (az / (2 * np.pi) * len(self.world.skyline)).astype(np.int64) % len(self.world.skyline)
        sk_tan = self.world.skyline[k]
        mask = (geom.tan_el[:, None] < sk_tan[None, :]) & (geom.tan_el[:, None] > -0.05)
        if mask.any():
            rr, cc = np.nonzero(mask)
            tile = self._atlas.opaque_index["skyline"]
            ix = mirror_index((az[cc] / (2 * np.pi) * 4096).astype(np.int64), TILE)
            iy = mirror_index(
                (np.arctan(geom.tan_el[rr]) / math.radians(6.0) * TILE).astype(np.int64), TILE
            )
            lvl = 2
            flat = (
                (lvl * self._opq_shape[0] + self._opq_y0[tile] + iy) * self._opq_shape[1]
                + self._opq_x0[tile]
                + ix
            )
            alb = self._opq[flat, :3].astype(np.float32) / 255.0
            light = self._amb * 1.1 + self._sun * 0.35 * max(
                math.sin(max(cond.sun_elevation, 0.0)), 0.0
            )
            col = alb * light[None, :]
            sky[rr, cc] = 0.55 * col + 0.45 * sky[rr, cc] * 0.8
            depth[rr, cc] = 1e4
        out = (sky.astype(np.float32), depth)
        self._sky_cache[key] = out
        return out

    # ------------------------------------------------------------------ rendering

    def _geom_cache(self, geom: _Geometry) -> _GeomCache:
        key = id(geom)
        gc = self._geom_caches.get(key)
        if gc is None:
            sky, _sky_depth = self._sky(geom)
            below = np.nonzero(geom.below)[0]
            hb = int(below[0]) if below.size else geom.height
            texel = GROUND_TILE_M / TILE
            with np.errstate(divide="ignore", invalid="ignore"):
                lvl = np.log2(np.maximum(geom.ground_fp / texel, 1e-6)) + 0.5
            lvl = np.clip(
                np.nan_to_num(lvl, nan=0.0, posinf=0.0), 0, self._atlas.opaque.shape[0] - 1
            )
            ah, aw = self._opq_shape
            lvl_off = (lvl.astype(np.int64) * ah * aw).astype(np.int32)
            sky4 = np.concatenate([sky[:hb], np.zeros((hb, sky.shape[1], 1), np.float32)], axis=2)
            gc = _GeomCache(
                hb,
                np.ascontiguousarray(sky4.reshape(-1, 4)),
                sky.shape[1],
                lvl_off[hb:, None].copy(),
            )
            self._geom_caches[key] = gc
        return gc

    def render_depth(self, pose: Pose2D) -> F32:
        """(H, W) float32 distance (m) along each ray of `render_panorama`'s geometry to the
        ground, wall or ceiling it meets, inf where it sees the sky (billboards left out)."""
        return self._surfaces(pose, 0.0, self._pano_geom)[0].depth

    def _render_linear(self, pose: Pose2D, t_s: float, geom: _Geometry) -> F32:
        """(H, W, 4) float32 linear radiance, B, G, R and a zero pad."""
        frame, gc, cphi, sphi = self._surfaces(pose, t_s, geom)
        img = self._shade(frame)
        if gc.hb:
            self._draw_sky(img, frame.wall, gc, cphi, sphi)
        p = np.array([float(pose.x_m), float(pose.y_m)])
        self._billboards(img, frame.depth, geom, p, float(pose.theta_rad), t_s)
        return img

    def _surfaces(
        self, pose: Pose2D, t_s: float, geom: _Geometry
    ) -> tuple[_Surfaces, _GeomCache, F32, F32]:
        """What every pixel sees before shading (ground, walls, ceilings), the geometry's
        cache and the columns' world ray directions (cos, sin)."""
        x, y, th = float(pose.x_m), float(pose.y_m), float(pose.theta_rad)
        if not all(math.isfinite(v) for v in (x, y, th, t_s)):
            raise ValueError(f"pose and time must be finite, got {pose}, t={t_s}")
        gc = self._geom_cache(geom)
        clouds = self.options.clouds
        if clouds.active:  # the direct sun's row of the light matrix, dimmed
            sun = np.array([[1.0], [clouds.sun_factor(t_s)]], np.float32)
            self._light_now = (self._light_m * sun).astype(np.float32)
        ct, st = math.cos(th), math.sin(th)
        cphi = (ct * geom.cos_b + st * geom.sin_b).astype(np.float32)  # world ray dir (W,)
        sphi = (st * geom.cos_b - ct * geom.sin_b).astype(np.float32)
        frame = _Surfaces.empty(geom.height, geom.width)
        roof_m = self._roofs.distance_m(x, y)
        self._near_interior = roof_m < INTERIOR_RANGE_M
        self._lamp_lit = False
        self._draw_ground(frame, geom, gc, x, y, cphi, sphi)
        if self._robot_shadow is not None and roof_m > 0:
            self._cast_robot_shadow(frame.direct, geom, cphi, sphi)
        p = np.array([x, y])
        # near an interior, a ray through its door meets lintels and furniture first
        hits = self._wall_hits(p, cphi, sphi, indoors=self._near_interior)
        if hits is not None:
            self._draw_walls(frame, geom, hits)
        if self._near_interior and gc.hb:
            self._draw_ceiling(frame, geom, gc.hb, p, (cphi, sphi))
        return frame, gc, cphi, sphi

    def _draw_ground(
        self,
        frame: _Surfaces,
        geom: _Geometry,
        gc: _GeomCache,
        x: float,
        y: float,
        cphi: F32,
        sphi: F32,
    ) -> None:
        """Every pixel below the horizon sees the ground (walls overwrite theirs later)."""
        hb = gc.hb
        aw = self._opq_shape[1]
        tg = geom.ground_t[hb:, None]
        gx = x + tg * cphi[None, :]
        gy = y + tg * sphi[None, :]
        gx0, gy0 = self._ground_origin
        gi = ((gx - gx0) * np.float32(1.0 / self._ground_res)).astype(np.int32)
        gj = ((gy - gy0) * np.float32(1.0 / self._ground_res)).astype(np.int32)
        gny, gnx = self._ground_shape
        np.clip(gi, 0, gnx - 1, out=gi)
        np.clip(gj, 0, gny - 1, out=gj)
        packed = self._ground_cells[gj * gnx + gi]
        scale = np.float32(TILE / GROUND_TILE_M)
        ix = _mirror_bits((gx * scale).astype(np.int32))
        iy = _mirror_bits((gy * scale).astype(np.int32))
        frame.tex[hb:] = self._ground_base[packed >> 8] + gc.ground_lvl_off + iy * aw + ix
        sun_h = math.sin(max(self.cond.sun_elevation, 0.0))
        frame.direct[hb:] = (packed & 255).astype(np.float32) * np.float32(sun_h / 255.0)
        frame.depth[hb:] = tg
        if self._near_interior:  # the ground under a roof is lit by the lamps alone
            roofs = self._roofs
            under = np.zeros(gx.shape, bool)
            for x0, y0, x1, y1 in roofs.rect.astype(np.float32):
                under |= (gx >= x0) & (gx <= x1) & (gy >= y0) & (gy <= y1)
            if under.any():
                frame.ambient[hb:][under] = 0.0
                frame.direct[hb:][under] = 0.0
                frame.lamp[hb:][under] = 1.0
                self._lamp_lit = True

    def _draw_ceiling(
        self, frame: _Surfaces, geom: _Geometry, hb: int, at: F64, rays: tuple[F32, F32]
    ) -> None:
        """Pixels above the horizon (the first `hb` rows) whose ray from `at` (x, y m) along
        `rays` (cos, sin per column) meets a ceiling before anything else: its tiles (mip
        level by footprint), lit by the lamps (`server.sim.ceiling`)."""
        cam_h = self.options.camera_height_m
        x, y = float(at[0]), float(at[1])
        hits = ceiling_hits(
            self._roofs, x, y, *rays, geom.tan_el[:hb], cam_h, frame.depth[:hb]
        )
        if hits is None:
            return
        aw = self._opq_shape[1]
        ah = self._opq_shape[0]
        scale = np.float32(TILE / GROUND_TILE_M)
        ix = _mirror_bits((hits.x_m * scale).astype(np.int32))
        iy = _mirror_bits((hits.y_m * scale).astype(np.int32))
        rows = hits.index // geom.width
        tan_el = geom.tan_el[rows]
        sin_el = tan_el / np.sqrt(1.0 + tan_el * tan_el)
        fp = hits.t_m * np.float32(2 * math.pi / geom.width) / np.maximum(sin_el, 0.05)
        lvl = np.log2(np.maximum(fp / np.float32(GROUND_TILE_M / TILE), 1e-6)) + 0.5
        lvl = np.clip(lvl, 0, self._atlas.opaque.shape[0] - 1).astype(np.int32)
        mat = hits.material
        base = (self._opq_y0[mat] * aw + self._opq_x0[mat]).astype(np.int32)
        flat = hits.index  # rows above the horizon come first: the same flat index
        frame.tex.reshape(-1)[flat] = base + lvl * (ah * aw) + iy * aw + ix
        for plane, value in ((frame.direct, 0.0), (frame.ambient, 0.0), (frame.lamp, 1.0)):
            plane.reshape(-1)[flat] = value
        frame.depth.reshape(-1)[flat] = hits.t_m
        frame.wall.reshape(-1)[flat] = CEILING
        self._lamp_lit = True

    def _wall_hits(
        self, p: F64, cphi: F32, sphi: F32, *, indoors: bool = False
    ) -> _WallHits | None:
        """Cull the walls (range, facing side, an interior's walls only near it), intersect
        every column ray with the rest and keep the `k_hits` nearest per column
        (`k_hits_indoor` `indoors`); None when no wall is left."""
        o = self.options
        walls = self._walls
        if not walls.count:
            return None
        rel_a = walls.a - p
        near = point_segment_distances(p, walls.a, walls.b) < o.wall_range_m
        front = (np.einsum("ij,ij->i", self._wall_normal, -rel_a) > 0) | walls.double_sided
        shown = walls.view != (2 if self._near_interior else 1)
        idx = np.nonzero(near & front & shown)[0]
        if not idx.size:
            return None
        a = (walls.a[idx] - p).astype(np.float32)
        e = (walls.b[idx] - walls.a[idx]).astype(np.float32)
        den: F32 = cphi[:, None] * e[None, :, 1] - sphi[:, None] * e[None, :, 0]
        num_t: F32 = (a[:, 0] * e[:, 1] - a[:, 1] * e[:, 0])[None, :]
        num_s: F32 = a[None, :, 0] * sphi[:, None] - a[None, :, 1] * cphi[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.float32(1.0) / den  # float32 throughout
            t = num_t * inv
            s = num_s * inv
        t[~((t > 0.05) & (s >= 0) & (s <= 1))] = np.inf
        K = min(o.k_hits_indoor if indoors else o.k_hits, idx.size)
        if idx.size > K:
            part = np.argpartition(t, K - 1, axis=1)[:, :K]
        else:
            part = np.broadcast_to(np.arange(idx.size), (cphi.shape[0], idx.size))
        tk = np.take_along_axis(t, part, axis=1)
        order = np.argsort(tk, axis=1)
        part = np.take_along_axis(part, order, axis=1)
        return _WallHits(
            t=np.take_along_axis(tk, order, axis=1).T,
            s=np.take_along_axis(s, part, axis=1).T,
            wall=idx[part.T],
        )

    def _draw_walls(self, frame: _Surfaces, geom: _Geometry, hits: _WallHits) -> None:
        """Each pixel takes the nearest hit whose wall spans its elevation: texel, lighting
        (Lambert, shadow height, a darker foot) and depth."""
        cam_h = self.options.camera_height_m
        W = geom.width
        aw = self._opq_shape[1]
        tk = hits.t
        valid = np.isfinite(tk)
        hk = self._walls.height[hits.wall].astype(np.float32)
        bk = self._walls.base[hits.wall].astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            top = np.where(valid, (hk - cam_h) / tk, -np.inf)
            bot = np.where(valid, (bk - cam_h) / tk, np.inf)
        te = geom.tan_el[:, None]
        win = frame.wall
        for k in range(tk.shape[0] - 1, -1, -1):
            win[(te <= top[k][None, :]) & (te >= bot[k][None, :])] = k
        base, vscale, shade_h, lam = self._wall_texels(hits, valid, W)
        tkf = tk.ravel()
        rr, cc = np.nonzero(win >= 0)
        if rr.size:
            kc = win[rr, cc].astype(np.int32) * W + cc.astype(np.int32)
            tp = tkf[kc]
            v = cam_h + tp * geom.tan_el[rr]
            wiy = (v * vscale[kc]).astype(np.int32) & (TILE - 1)
            frame.tex[rr, cc] = base[kc] - wiy * aw
            frame.direct[rr, cc] = lam[kc] * np.clip(
                (v - shade_h[kc]) * np.float32(1 / 0.3) + 0.5, 0, 1
            )
            foot = np.clip(v * np.float32(1 / 1.2), 0, 1)  # a darker foot
            frame.ambient[rr, cc] = 0.65 + 0.35 * foot
            frame.depth[rr, cc] = tp
            inside = self._walls.indoor[hits.wall].ravel()[kc]  # lit by the lamps instead
            if self._lamp_lit or inside.any():  # (and no wall keeps the floor's lamp light)
                frame.ambient[rr[inside], cc[inside]] = 0.0
                frame.lamp[rr, cc] = np.where(inside, 0.75 + 0.25 * foot, 0.0)
                self._lamp_lit = True

    def _wall_texels(
        self, hits: _WallHits, valid: NDArray[np.bool_], W: int
    ) -> tuple[NDArray[np.int32], F32, F32, F32]:
        """Per (hit, column), flattened (K * W,): the atlas index of the texel column at the
        wall's foot (mip level by footprint), texels per metre of height, the shadow height
        (m) there and the wall's Lambert factor."""
        walls = self._walls
        lt = self._light
        ah, aw = self._opq_shape
        wid, tk = hits.wall, hits.t
        u_loc = np.where(valid, hits.s, 0) * self._wall_len[wid]
        u = u_loc + walls.u0[wid]
        tile_u = walls.tile_m[wid, 0]
        mat = walls.material[wid]
        wix = np.mod((u / tile_u * TILE).astype(np.int64), 2 * TILE)
        wix = np.where(wix < TILE, wix, 2 * TILE - 1 - wix)
        fp = np.where(valid, tk, 1.0) * (2 * math.pi / W) / (tile_u / TILE)
        lvl = np.clip(np.log2(np.maximum(fp, 1e-6)) + 0.5, 0, self._atlas.opaque.shape[0] - 1)
        base = (
            (
                (lvl.astype(np.int64) * ah + self._opq_y0[mat] + TILE - 1) * aw
                + self._opq_x0[mat]
                + wix
            )
            .astype(np.int32)
            .ravel()
        )
        vscale = (TILE / walls.tile_m[wid, 1]).astype(np.float32).ravel()
        si = lt.wall_sh_off[wid] + np.minimum((u_loc / 0.5).astype(np.int64), lt.wall_sh_n[wid] - 1)
        shade_h = lt.wall_sh[si].ravel()
        lam = lt.wall_lambert[wid].astype(np.float32).ravel()
        return base, vscale, shade_h, lam

    def _shade(self, frame: _Surfaces) -> F32:
        """(H, W, 4) linear radiance of every opaque pixel: albedo x (ambient, direct and,
        where any pixel takes it, lamp) light."""
        alb = self._opq32[frame.tex.ravel()].view(np.uint8).reshape(-1, 4).astype(np.float32)
        if self._lamp_lit:
            factors = np.stack([frame.ambient.ravel(), frame.direct.ravel(), frame.lamp.ravel()])
            light = factors.T @ np.concatenate([self._light_now, self._lamp_m]).astype(np.float32)
        else:
            factors = np.stack([frame.ambient.ravel(), frame.direct.ravel()], axis=1)
            light = factors @ self._light_now
        alb *= light
        return alb.reshape(*frame.tex.shape, 4)

    def _draw_sky(
        self, img: F32, wall: NDArray[np.int8], gc: _GeomCache, cphi: F32, sphi: F32
    ) -> None:
        """Sky and far skyline, by world azimuth, above the horizon where no wall is."""
        hb = gc.hb
        phi = np.arctan2(sphi, cphi)
        ws = gc.sky_width
        jcol = (np.mod(phi, 2 * np.pi) * (ws / (2 * np.pi))).astype(np.int64) % ws
        flat_j = (np.arange(hb)[:, None] * ws + jcol[None, :]).reshape(-1)
        sky = gc.sky_flat.view(np.complex128).ravel()[flat_j].view(np.float32)
        sky_m = wall[:hb] < 0
        np.copyto(img[:hb], sky.reshape(hb, cphi.shape[0], 4), where=sky_m[..., None])

    def _cast_robot_shadow(self, direct: F32, geom: _Geometry, cphi: F32, sphi: F32) -> None:
        """Darken the ground where the robot's own body and camera mast cast their shadow."""
        assert self._robot_shadow is not None
        mast_len, body_at, body_half = self._robot_shadow
        reach = max(mast_len, body_at + body_half) + 0.3
        rows = np.nonzero(geom.below & (geom.ground_t <= reach))[0]
        if rows.size == 0:
            return
        k0 = int(rows[0])
        tg = geom.ground_t[k0:, None]
        sx, sy = (np.float32(v) for v in self._sun_dir)
        a = -(tg * (cphi * sx + sphi * sy)[None, :])  # along the shadow (away from the sun)
        b = tg * (sphi * sx - cphi * sy)[None, :]  # across it
        mast = (a > 0) & (a < mast_len) & (np.abs(b) < 0.04)
        body = (np.abs(a - body_at) < body_half) & (np.abs(b) < 0.3)
        direct[k0:][mast | body] = 0.0

    def _billboards(
        self, img: F32, depth: F32, geom: _Geometry, p: F64, th: float, t_s: float
    ) -> None:
        """Draw the billboards in range, depth-tested against `depth`, into `img`: small
        ones all at once, large ones one by one from far to near."""
        o = self.options
        cam_h = o.camera_height_m
        pos, width, height, spr, vis = self._billboard_instances(t_s)
        if pos.shape[0] == 0:
            return
        rel = pos - p
        dist = np.hypot(rel[:, 0], rel[:, 1])
        keep = (dist < o.billboard_range_m) & (dist > 0.3)
        if not keep.any():
            return
        ids = np.nonzero(keep)[0]
        rel, dist = rel[ids], dist[ids]
        width, height, spr, vis = width[ids], height[ids], spr[ids], vis[ids]
        W = geom.width
        bearing = np.angle(np.exp(1j * (th - np.arctan2(rel[:, 1], rel[:, 0]))))
        cc = (bearing + np.pi) / (2 * np.pi) * W - 0.5
        hw = np.arctan(width / 2 / dist) / (2 * np.pi) * W
        c_lo = np.floor(cc - hw + 0.5).astype(np.int64)
        c_hi = np.floor(cc + hw + 0.5).astype(np.int64)
        tan_top = (height - cam_h) / dist
        tan_bot = -cam_h / dist
        neg = -geom.tan_el
        r_lo = np.searchsorted(neg, -tan_top, side="left")
        r_hi = np.searchsorted(neg, -tan_bot, side="right") - 1
        nc = np.maximum(c_hi - c_lo + 1, 0)
        nr = np.maximum(r_hi - r_lo + 1, 0)
        size = nc * nr
        light_b = self._billboard_light(rel, dist, vis)
        base_b = self._sprite_base(dist, width, spr, W)
        small = np.nonzero((size > 0) & (size <= _BIG_BILLBOARD_PX))[0]
        if small.size:
            self._billboards_batch(
                img, depth, geom, small, size, c_lo, r_lo, nc, cc, hw, dist, height, base_b, light_b
            )
        big = np.nonzero(size > _BIG_BILLBOARD_PX)[0]
        for i in big[np.argsort(-dist[big])]:  # far to near
            self._billboard_one(
                img,
                depth,
                geom,
                int(i),
                spr,
                c_lo,
                c_hi,
                r_lo,
                r_hi,
                cc,
                hw,
                dist,
                height,
                base_b,
                light_b,
            )

    def _billboard_instances(self, t_s: float) -> tuple[F64, F64, F64, NDArray[np.int64], F32]:
        """Every billboard at time `t_s`, the world's then the pedestrians: (B, 2) foot
        positions (m), (B,) widths and heights (m), sprite tiles, sun visibility at the foot."""
        bills = self.world.billboards
        pos_list = [bills.pos]
        w_list = [bills.width]
        h_list = [bills.height]
        spr_list = [bills.sprite.astype(np.int64)]
        vis_list = [self._light.bill_vis]
        if self._people.pedestrians:
            ppos, var, size = self._people.positions_at(t_s)
            pos_list.append(ppos)
            w_list.append(size[:, 0])
            h_list.append(size[:, 1])
            spr_list.append(self._person_sprites[var])
            vis_list.append(self._vis_at(self._light, ppos))
        return (
            np.concatenate(pos_list),
            np.concatenate(w_list),
            np.concatenate(h_list),
            np.concatenate(spr_list),
            np.concatenate(vis_list),
        )

    def _billboard_light(self, rel: F64, dist: F64, vis: F32) -> F32:
        """(B, 4) light per billboard: ambient + sun, brighter when the camera sees the
        sunlit side (`rel` (B, 2) billboard minus camera, `dist` (B,) its length, m)."""
        cond = self.cond
        view = -rel / np.maximum(dist, 1e-6)[:, None]  # from billboard towards camera
        facing = 0.55 + 0.45 * (view @ self._sun_dir)
        direct = (vis * facing * (0.5 * math.cos(max(cond.sun_elevation, 0.0)) + 0.3)).astype(
            np.float32
        )
        light: F32 = np.stack([np.ones_like(direct), direct], axis=1) @ self._light_now
        return light

    def _sprite_base(
        self, dist: F64, width: F64, spr: NDArray[np.int64], W: int
    ) -> NDArray[np.int64]:
        """(B,) flat index of each billboard's sprite tile in the sprite atlas, at the mip
        level of its texel footprint at `dist` (m) in a `W`-column panorama."""
        n_lvl = self._atlas.sprites.shape[0] - 1
        fp_b = dist * (2 * math.pi / W) / (width / SPRITE)
        lvl_b = np.clip(np.log2(np.maximum(fp_b, 1e-6)) + 0.5, 0, n_lvl).astype(np.int64)
        base: NDArray[np.int64] = (
            lvl_b * self._spr_shape[0] + self._spr_y0[spr]
        ) * self._spr_shape[1] + self._spr_x0[spr]
        return base

    def _billboards_batch(
        self,
        img: F32,
        depth: F32,
        geom: _Geometry,
        sel: NDArray[np.intp],
        size: NDArray[np.int64],
        c_lo: NDArray[np.int64],
        r_lo: NDArray[np.intp],
        nc: NDArray[np.int64],
        cc: F64,
        hw: F64,
        dist: F64,
        height: F64,
        base_b: NDArray[np.int64],
        light_b: F32,
    ) -> None:
        """Small billboards, all at once: candidate pixels, depth test, nearest wins."""
        cam_h = self.options.camera_height_m
        W, H = geom.width, geom.height
        size = size[sel]
        total = int(size.sum())
        bid = np.repeat(sel, size)
        start = np.concatenate([[0], np.cumsum(size)[:-1]])
        local = np.arange(total) - np.repeat(start, size)
        ncb = nc[bid]
        col = c_lo[bid] + local % ncb
        row = r_lo[bid] + local // ncb
        u = (col - cc[bid]) / (2 * hw[bid]) + 0.5
        d = dist[bid].astype(np.float32)
        z = cam_h + d * geom.tan_el[row]
        v = (height[bid] - z) / height[bid]
        good = (u >= 0) & (u < 1) & (v >= 0) & (v < 1)
        colw = np.mod(col, W)
        good &= d < depth[row, colw]
        if not good.any():
            return
        bid, u, v, d, row, colw = bid[good], u[good], v[good], d[good], row[good], colw[good]
        ix = np.minimum((u * SPRITE).astype(np.int64), SPRITE - 1)
        iy = np.minimum((v * SPRITE).astype(np.int64), SPRITE - 1)
        texel = (
            self._spr32[base_b[bid] + iy * self._spr_shape[1] + ix].view(np.uint8).reshape(-1, 4)
        )
        hit = texel[:, 3] > 24
        if not hit.any():
            return
        texel, d, row, colw, bid = texel[hit], d[hit], row[hit], colw[hit], bid[hit]
        pix = row * W + colw
        zbuf = np.full(H * W, np.inf, np.float32)
        np.minimum.at(zbuf, pix, d)
        win = d <= zbuf[pix]
        texel, pix, bid, d = texel[win], pix[win], bid[win], d[win]
        col_lin = texel.astype(np.float32)
        col_lin *= light_b[bid]
        a = texel[:, 3].astype(np.float32) * np.float32(1.0 / 255.0)
        flat_img = img.reshape(-1, 4).view(np.complex128).ravel()  # one 16-byte item per pixel
        bg = flat_img[pix].view(np.float32).reshape(-1, 4)
        col_lin -= bg
        out = bg + cv2.multiply(col_lin, cv2.merge([a, a, a, a]).reshape(-1, 4))
        flat_img[pix] = out.view(np.complex128).ravel()
        solid = a > 0.5
        depth.reshape(-1)[pix[solid]] = d[solid]

    def _billboard_one(
        self,
        img: F32,
        depth: F32,
        geom: _Geometry,
        i: int,
        spr: NDArray[np.int64],
        c_lo: NDArray[np.int64],
        c_hi: NDArray[np.int64],
        r_lo: NDArray[np.intp],
        r_hi: NDArray[np.intp],
        cc: F64,
        hw: F64,
        dist: F64,
        height: F64,
        base_b: NDArray[np.int64],
        light_b: F32,
    ) -> None:
        """One large billboard: separable texture coordinates over its screen rectangle.

        The rectangle is split at the sprite's `v_split` into an upper and a lower part, each
        cropped to the sprite's opaque columns there (a tree's trunk is narrow).
        """
        cam_h = self.options.camera_height_m
        cols = np.arange(c_lo[i], c_hi[i] + 1)
        u = (cols - cc[i]) / (2 * hw[i]) + 0.5
        rows = np.arange(r_lo[i], r_hi[i] + 1)
        d = np.float32(dist[i])
        v = (height[i] - (cam_h + d * geom.tan_el[rows])) / height[i]
        v_split, ut0, ut1, ub0, ub1 = self._sprite_meta[spr[i]]
        for vm, u0, u1 in (
            ((v >= 0) & (v < v_split), ut0, ut1),
            ((v >= v_split) & (v < 1), ub0, ub1),
        ):
            cm = (u >= u0) & (u < u1)
            if vm.any() and cm.any():
                self._blit(
                    img, depth, geom.width, i, rows[vm], v[vm], cols[cm], u[cm], d, base_b, light_b
                )

    def _blit(
        self,
        img: F32,
        depth: F32,
        W: int,
        i: int,
        rows: NDArray[np.intp],
        v: F64,
        cols: NDArray[np.int64],
        u: F64,
        d: np.float32,
        base_b: NDArray[np.int64],
        light_b: F32,
    ) -> None:
        ix = np.minimum((u * SPRITE).astype(np.int64), SPRITE - 1)
        iy = np.minimum((v * SPRITE).astype(np.int64), SPRITE - 1)
        flat = base_b[i] + iy[:, None] * self._spr_shape[1] + ix[None, :]
        tex = self._spr32[flat].view(np.uint8).reshape(rows.size, cols.size, 4)
        r0, r1 = int(rows[0]), int(rows[-1]) + 1
        c0, c1 = int(cols[0]), int(cols[-1]) + 1
        if c0 >= 0 and c1 <= W:  # no wrap: work on views
            csel: slice | NDArray[np.int64] = slice(c0, c1)
        else:
            csel = np.mod(cols, W)
        dsub = depth[r0:r1, csel]
        a = tex[..., 3].astype(np.float32) * np.float32(1.0 / 255.0)
        a[(dsub <= d) | (a < 0.1)] = 0.0
        if not a.any():
            return
        lit = cv2.multiply(tex.astype(np.float32), tuple(float(x) for x in light_b[i]))
        img[r0:r1, csel] = cv2.blendLinear(np.ascontiguousarray(img[r0:r1, csel]), lit, 1.0 - a, a)
        depth[r0:r1, csel] = np.where(a > 0.5, d, dsub)

    # ------------------------------------------------------------------ camera

    def _metering_weights(self, geom: _Geometry) -> F32:
        """Row weights for auto-gain metering: donut area per row (radius), 0 outside the ring."""
        lo, hi = self.camera_model.elevation_deg
        r0, r1 = self.camera_model.radius_px
        r = np.arange(geom.height)
        el = geom.el_top_deg - (r + 0.5) * (geom.el_top_deg - geom.el_bot_deg) / geom.height
        rho = r0 + (el - lo) * (r1 - r0) / (hi - lo)
        w = np.where((el >= lo) & (el <= hi), np.abs(rho), 0.0)
        return (w / max(w.sum(), 1e-9)).astype(np.float32)

    def _target_gain(self, lin: F32, weights: F32) -> float:
        lum = lin[:, ::3] @ np.array([0.114, 0.587, 0.299, 0.0], np.float32)  # (H, W/3)
        lum = np.minimum(lum, 4.0)  # the sun disc should not dominate the meter
        mean = float(weights @ lum.mean(axis=1))
        key = 0.2 * 2.0**self.cond.exposure_bias
        g = key / max(mean, 1e-6)
        return float(np.clip(g, 0.25, self.cond.gain_max))

    def _tone_lut(self) -> U8:
        """256-entry tone curve over the sqrt-encoded exposure (code c <-> linear 2 (c/255)^2)."""
        cond = self.cond
        x = 2.0 * (np.arange(256, dtype=np.float64) / 255.0) ** 2
        y = np.power(np.clip(x, 0, None), 1 / 2.2)
        y = 0.5 + (y - 0.5) * cond.contrast
        # soft shoulder then hard clip
        y = np.where(y > 0.85, 0.85 + (y - 0.85) * 0.6, y)
        return np.clip(y * 255.0 + 0.5, 0, 255).astype(np.uint8)

    def _tone(
        self, lin: F32, gain: float, white_balance: tuple[float, float, float] | None = None
    ) -> U8:
        """(H, W, 3) uint8 BGR from (H, W, 4) linear radiance: gain, saturation, tone curve;
        `white_balance` multiplies the (B, G, R) channels."""
        bgr = cv2.cvtColor(lin, cv2.COLOR_BGRA2BGR)
        sat = self.cond.saturation
        w = np.array([0.114, 0.587, 0.299], np.float32)
        m = (sat * np.eye(3) + (1 - sat) * np.ones((3, 1)) * w[None, :]) * gain / 2.0
        if white_balance is not None:
            m = np.asarray(white_balance)[:, None] * m
        enc = cv2.transform(bgr, m.astype(np.float32))  # linear * gain / 2, saturation applied
        np.maximum(enc, 0, out=enc)
        enc = cv2.sqrt(enc)  # sqrt encoding keeps dark detail in 8 bits
        code = cv2.convertScaleAbs(enc, alpha=255.0)
        return np.asarray(cv2.LUT(code, self._lut), np.uint8)

    def _wobble(self, t_s: float) -> tuple[float, float]:
        a = self.options.wobble_px
        if a <= 0:
            return 0.0, 0.0
        ph = (self.seed % 997) * 0.37
        dx = a * (
            0.7 * math.sin(2 * math.pi * 0.9 * t_s + ph)
            + 0.3 * math.sin(2 * math.pi * 6.3 * t_s + 2 * ph)
        )
        dy = a * (
            0.7 * math.cos(2 * math.pi * 0.7 * t_s + ph)
            + 0.3 * math.sin(2 * math.pi * 5.1 * t_s + 3 * ph)
        )
        return dx, dy

    def _add_noise(self, raw: U8, sigma: float, rng: np.random.Generator) -> U8:
        q = max(1, round(sigma * 2))  # 0.5 DN steps
        bank = self._noise_cache.get(q)
        h, w = raw.shape[:2]
        pad = 16
        if bank is None:
            nrng = np.random.default_rng([self.seed & 0xFFFFFFFF, 0x9015E, q])
            n = nrng.standard_normal((h + pad, w + pad, 3), dtype=np.float32) * (q / 2.0)
            bank = (np.clip(n, 0, 255).astype(np.uint8), np.clip(-n, 0, 255).astype(np.uint8))
            self._noise_cache[q] = bank
        dy, dx = (int(v) for v in rng.integers(0, pad, 2))
        pos = bank[0][dy : dy + h, dx : dx + w]
        neg = bank[1][dy : dy + h, dx : dx + w]
        return np.asarray(cv2.subtract(cv2.add(raw, pos), neg), np.uint8)


def _sprite_meta(sprites: U8) -> F64:
    """(n_tiles, 5) per sprite tile: v_split and opaque u-ranges above/below it (any level).

    v_split is where the opaque width first drops below half its maximum going down (a
    tree's crown ends, its trunk begins); 1.0 when it never does.
    """
    _levels, sh, sw, _ = sprites.shape
    alpha = (
        sprites[:3, ..., 3].max(axis=0) > 24
    )  # (sh, sw) over the sharp levels near billboards use
    rows, cols = sh // SPRITE, sw // SPRITE
    out = []
    for t in range(rows * cols):
        r, c = divmod(t, cols)
        a = alpha[r * SPRITE : (r + 1) * SPRITE, c * SPRITE : (c + 1) * SPRITE]
        width = a.sum(axis=1)
        if width.max() == 0:
            out.append((1.0, 0.0, 1.0, 0.0, 1.0))
            continue
        peak = int(np.argmax(width))
        low = np.nonzero(width[peak:] < 0.5 * width.max())[0]
        split = (peak + int(low[0])) if low.size else SPRITE

        def span(block: NDArray[np.bool_]) -> tuple[float, float]:
            cols_on = np.nonzero(block.any(axis=0))[0]
            if cols_on.size == 0:
                return 0.0, 0.0
            return cols_on[0] / SPRITE, (cols_on[-1] + 1) / SPRITE

        out.append((split / SPRITE, *span(a[:split]), *span(a[split:])))
    return np.asarray(out, np.float64)


_NO_OPTICS = OpticsEffects()
_BIG_BILLBOARD_PX = 600  # billboards covering more pixels are drawn one by one


def _shadow_px(pts: F64, origin: tuple[float, float]) -> NDArray[np.int32]:
    """(N, 2) shadow-map coordinates of world points (m) in 1/16 px (cv2 drawing, shift 4)."""
    q = (pts - np.array(origin)) / SHADOW_RES_M * 16.0
    out: NDArray[np.int32] = np.round(q).astype(np.int32)
    return out


def _time_key(t_s: float) -> int:
    return round(t_s * 1000.0) & 0x7FFFFFFFFFFFFFFF


def _rays_from_points(q: F64, d: F64, a: F64, b: F64) -> F64:
    """(M, S) ray parameters of rays q_m + t d against segments a->b (inf if none)."""
    e = b - a  # (S, 2)
    w = a[None, :, :] - q[:, None, :]  # (M, S, 2)
    den = d[0] * e[:, 1] - d[1] * e[:, 0]  # (S,)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / den[None, :]
        s = (w[..., 0] * d[1] - w[..., 1] * d[0]) / den[None, :]
    ok = (np.abs(den)[None, :] > 1e-12) & (t > 1e-6) & (s >= 0) & (s <= 1)
    return np.where(ok, t, np.inf)


class _DonutWarp:
    """Precomputed remap from a render-geometry panorama to the raw donut frame.

    The exact inverse of `core.camera.CameraModel.raw_coordinates`: raw pixel (x, y) ->
    angle a = atan2(cy - y, x - cx), radius rho -> bearing b = forward - a (clockwise) or
    a - forward, elevation linear in rho -> panorama (column, row). Mirror wobble (the
    mirror centre moving by (ox, oy) px) is applied to the small panorama first, through the
    analytic derivatives of that mapping, so the big donut tables stay fixed-point and fixed.
    """

    PAD = 4

    def __init__(self, model: CameraModel, geom: _Geometry, raw_shape: tuple[int, int]) -> None:
        h, w = raw_shape
        cx, cy = model.center_px
        r0, r1 = model.radius_px
        lo, hi = model.elevation_deg
        per_px = (hi - lo) / (r1 - r0)  # deg of elevation per px of radius (signed)
        rho_top = r0 + (geom.el_top_deg - lo) / per_px
        rho_bot = r0 + (geom.el_bot_deg - lo) / per_px
        rmin, rmax = max(0.0, min(rho_top, rho_bot)), max(rho_top, rho_bot)
        x0 = int(max(0, math.floor(cx - rmax - 2))) // 8 * 8
        x1 = int(min(w, -(-math.ceil(cx + rmax + 3) // 8) * 8))
        y0 = int(max(0, math.floor(cy - rmax - 2))) // 8 * 8
        y1 = int(min(h, -(-math.ceil(cy + rmax + 3) // 8) * 8))
        self.roi = (y0, y1, x0, x1)
        self.shape = (h, w)
        sign = 1.0 if model.bearing_clockwise else -1.0
        W, H = geom.width, geom.height
        span = geom.el_top_deg - geom.el_bot_deg
        # raw -> padded panorama tables (fixed point)
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float64)
        dx = xx - cx
        dy = cy - yy
        rho = np.hypot(dx, dy)
        a = np.degrees(np.arctan2(dy, dx))
        b = np.mod(sign * (model.forward_deg - a) + 180.0, 360.0) - 180.0
        el = lo + (rho - r0) * per_px
        col = (b + 180.0) * W / 360.0 - 0.5 + self.PAD
        row = (geom.el_top_deg - el) * H / span - 0.5
        inside = (rho >= rmin) & (rho <= rmax)
        col = np.where(inside, col, -100.0).astype(np.float32)
        row = np.where(inside, row, -100.0).astype(np.float32)
        self.map1, self.map2 = cv2.convertMaps(col, row, cv2.CV_16SC2)
        # wobble: d(col, row)/d(raw x, y) at each panorama pixel
        c = np.arange(W, dtype=np.float64)
        bc = (c + 0.5) * 360.0 / W - 180.0
        ac = np.radians(model.forward_deg - sign * bc)  # raw angle of each column
        r = np.arange(H, dtype=np.float64)
        el_r = geom.el_top_deg - (r + 0.5) * span / H
        rho_r = np.maximum(np.abs(r0 + (el_r - lo) / per_px), 1.0)
        kcol = -sign * W / 360.0 * (180.0 / math.pi)  # d col / d a (a in rad)
        krow = -per_px * H / span  # d row / d rho
        sa, ca = np.sin(ac)[None, :], np.cos(ac)[None, :]
        inv_r = 1.0 / rho_r[:, None]
        self.dcol_dx = (kcol * (-sa * inv_r)).astype(np.float32)
        self.dcol_dy = (kcol * (-ca * inv_r)).astype(np.float32)
        self.drow_dx = np.broadcast_to(krow * ca, (H, W)).astype(np.float32)
        self.drow_dy = np.broadcast_to(krow * -sa, (H, W)).astype(np.float32)
        gy, gx = np.mgrid[0:H, 0:W].astype(np.float32)
        self.grid_c, self.grid_r = gx, gy

    def warp_roi(self, pano: U8, wobble: tuple[float, float] = (0.0, 0.0)) -> U8:
        """The `roi` crop of the raw frame (the donut's bounding box) from a panorama."""
        ox, oy = (np.float32(v) for v in wobble)
        if ox or oy:
            mc = self.grid_c - ox * self.dcol_dx - oy * self.dcol_dy
            mr = self.grid_r - ox * self.drow_dx - oy * self.drow_dy
            pano = np.asarray(
                cv2.remap(pano, mc, mr, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP), np.uint8
            )
        p = self.PAD
        padded = cv2.copyMakeBorder(pano, 0, 0, p, p, cv2.BORDER_WRAP)
        roi = cv2.remap(
            padded,
            self.map1,
            self.map2,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        return np.asarray(roi, np.uint8)

    def place(self, roi: U8) -> U8:
        """The full raw frame: black outside the donut's bounding box."""
        out = np.zeros((*self.shape, 3), np.uint8)
        y0, y1, x0, x1 = self.roi
        out[y0:y1, x0:x1] = roi
        return out

    def warp(self, pano: U8, wobble: tuple[float, float] = (0.0, 0.0)) -> U8:
        """(h, w, 3) raw frame from a render-geometry panorama; mirror centre moved `wobble` px."""
        return self.place(self.warp_roi(pano, wobble))
