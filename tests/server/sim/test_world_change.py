"""`server.sim.world_change` and `server.sim.seasons`: the world of a later visit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.camera import CameraModel
from core.types import Pose2D
from server.sim.render import Renderer
from server.sim.seasons import seasonal_atlas
from server.sim.textures import SPRITE, TILE, build_atlas
from server.sim.world import World, build_world, point_segment_distances
from server.sim.world_change import (
    MOVABLE,
    ROUTE_CLEAR_M,
    WALL_CLEAR_M,
    WorldChange,
    changed_world,
)


@pytest.fixture(scope="module")
def campus() -> World:
    return build_world("campus", seed=0)


def _kinds(world: World, sprite: np.ndarray) -> list[str]:
    names = {i: n for n, i in world.atlas.sprite_index.items()}
    return [names[int(s)] for s in sprite]


def test_no_change_is_the_same_world(plaza: World) -> None:
    assert changed_world(plaza, WorldChange()) is plaza
    with pytest.raises(ValueError, match="structure"):
        WorldChange(structure=1.5)


def test_a_rearranged_campus_moves_removes_and_adds_only_movable_things(campus: World) -> None:
    """Every movable thing changed: each one moved (within 3 m) or gone, as many new ones
    (cars and bikes among them); every fixed thing where it was; nothing moved or new in
    the routes' corridors or in a wall; the same change twice is the same world, another
    seed another one."""
    change = WorldChange(structure=1.0, seed=3)
    after = changed_world(campus, change)
    old, new = campus.billboards, after.billboards
    old_kinds, new_kinds = _kinds(campus, old.sprite), _kinds(after, new.sprite)
    same = [
        bool(
            np.any(np.all(np.isclose(old.pos, new.pos[i]), axis=1) & (old.sprite == new.sprite[i]))
        )
        for i in range(new.count)
    ]
    fixed = [i for i, k in enumerate(old_kinds) if k not in MOVABLE]
    movable = len(old_kinds) - len(fixed)
    assert movable >= 10
    # the fixed things are all still there, in their order, first
    assert np.array_equal(
        old.pos[fixed], new.pos[[i for i, s in enumerate(same) if s]][: len(fixed)]
    )
    changed = [i for i in range(new.count) if not same[i]]
    assert not any(same[i] and new_kinds[i] in MOVABLE for i in range(new.count))  # all moved
    near_old = [
        float(np.min(np.hypot(*(old.pos[old.sprite == new.sprite[i]] - new.pos[i]).T)))
        if new_kinds[i] in MOVABLE else math.inf
        for i in changed
    ]  # fmt: skip
    moved = sum(d <= 3.0 + 1e-9 for d in near_old)
    added = len(changed) - moved
    assert 0.25 * movable <= moved <= 0.75 * movable, (moved, movable)
    assert added >= 0.8 * movable and {"car", "bike"} <= {new_kinds[i] for i in changed}
    a = np.concatenate([r.waypoints[:-1] for r in campus.routes.values()])
    b = np.concatenate([r.waypoints[1:] for r in campus.routes.values()])
    for i in changed:
        p, r = new.pos[i], new.radius[i]
        assert point_segment_distances(p, a, b).min() - r >= ROUTE_CLEAR_M - 1e-9
        walls = point_segment_distances(p, campus.walls.a, campus.walls.b).min()
        assert walls - r >= WALL_CLEAR_M - 1e-9
    again = changed_world(campus, change)
    assert np.array_equal(again.billboards.pos, new.pos)
    other = changed_world(campus, WorldChange(structure=1.0, seed=4))
    assert other.billboards.count != new.count or not np.array_equal(other.billboards.pos, new.pos)
    assert after.walls is campus.walls and after.routes is campus.routes


def test_autumn_thins_the_leaves_dries_the_lawn_and_rain_darkens_the_paths() -> None:
    base = build_atlas(0)
    autumn = seasonal_atlas(0, foliage=0.3, grass_dry=1.0, wet=1.0)
    x0, y0 = base.sprite_origin(base.sprite_index["tree_round"])
    before = base.sprites[0, y0 : y0 + SPRITE, x0 : x0 + SPRITE, 3].astype(float).sum()
    after = autumn.sprites[0, y0 : y0 + SPRITE, x0 : x0 + SPRITE, 3].astype(float).sum()
    assert 0.2 < after / before < 0.55  # 30 % of the leaf texels, the trunk whole
    x0, y0 = base.opaque_origin(base.opaque_index["grass"])
    green = base.opaque[0, y0 : y0 + TILE, x0 : x0 + TILE, :3].astype(float).mean(axis=(0, 1))
    dry = autumn.opaque[0, y0 : y0 + TILE, x0 : x0 + TILE, :3].astype(float).mean(axis=(0, 1))
    assert green[1] > green[2] + 20 and dry[2] > green[2] + 20  # BGR: red rises in the lawn
    x0, y0 = base.opaque_origin(base.opaque_index["path"])
    dry_path = base.opaque[:, y0 : y0 + TILE, x0 : x0 + TILE, :3].astype(float).mean()
    wet_path = autumn.opaque[:, y0 : y0 + TILE, x0 : x0 + TILE, :3].astype(float).mean()
    assert wet_path / dry_path == pytest.approx(0.6, abs=0.02)
    x0, y0 = base.opaque_origin(base.opaque_index["facade_brick"])
    brick = np.s_[:, y0 : y0 + TILE, x0 : x0 + TILE]
    assert np.array_equal(base.opaque[brick], autumn.opaque[brick])
    assert seasonal_atlas(0) is base


def test_a_later_visit_renders_differently_and_no_change_renders_the_same(
    model: CameraModel, plaza: World
) -> None:
    pose = Pose2D(10.0, 0.0, 0.0)
    taught = Renderer(plaza, model, "12:46-sunny", seed=1).render_panorama(pose, grey=True)
    same = Renderer(changed_world(plaza, WorldChange()), model, "12:46-sunny", seed=1)
    assert np.array_equal(taught, same.render_panorama(pose, grey=True))
    # (change, share of pixels changed by more than 25 grey levels at least): the plaza's
    # few benches are small in the view, the leaves and the lawn are everywhere
    for change, share in (
        (WorldChange(structure=1.0), 0.001),
        (WorldChange(foliage=0.2, grass_dry=1.0), 0.02),
        (WorldChange(wet=1.0), 0.002),
    ):
        later = Renderer(changed_world(plaza, change), model, "12:46-sunny", seed=1)
        diff = np.abs(later.render_panorama(pose, grey=True).astype(int) - taught)
        assert (diff > 25).mean() > share, change


def test_the_simulator_repeats_in_the_changed_world_and_its_new_things_are_solid(
    campus: World, plaza: World
) -> None:
    from server.sim.hardware import SimHardware

    change = WorldChange(structure=1.0, seed=2)
    sim = SimHardware(world=campus, world_change=change)
    try:
        assert sim.world is not campus and sim.world_change == change
        centres = sim.model.obstacles.centres
        kinds = _kinds(sim.world, sim.world.billboards.sprite)
        new = [i for i, k in enumerate(kinds) if k in ("car", "bike")]
        assert new, "nothing added"
        for i in new:
            p = sim.world.billboards.pos[i]
            assert np.min(np.hypot(*(centres - p).T)) < 1e-9  # an obstacle where it stands
    finally:
        sim.close()
    shorthand = SimHardware(world_name="plaza", world=plaza, scene_change=0.5)
    try:
        assert shorthand.world_change == WorldChange(structure=0.5, seed=0)
        assert not shorthand.render_options or not shorthand.render_options.clouds.active
    finally:
        shorthand.close()
    autumn = SimHardware(world_name="plaza", world=plaza, season=1.0, scene_change=0.25)
    try:
        assert autumn.world_change == WorldChange(structure=0.25, foliage=0.2, grass_dry=1.0)
    finally:
        autumn.close()
    cloudy = SimHardware(world_name="plaza", world=plaza, world_change=WorldChange(clouds=0.4))
    try:  # the same world, under clouds that pass the sun (`server.sim.clouds`)
        assert cloudy.world is plaza and cloudy.render_options.clouds.cover == 0.4
    finally:
        cloudy.close()
    assert math.isfinite(float(plaza.billboards.pos.sum()))
