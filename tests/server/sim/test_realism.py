"""The realism presets: `easy` (today's simulator) and `campus`, chosen in the config, by
`retrace serve --sim --realism` and `retrace eval --realism`; `campus` is the default."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from server.cli import build_parser
from server.commands.eval import options_from_args
from server.commands.serve import settings_from_args
from server.config import Settings
from server.eval.options import EvalOptions
from server.hardware import build_sim
from server.sim.hardware import SimHardware
from server.sim.realism import DEFAULT_REALISM, PRESETS, REALISM_NAMES, realism
from server.sim.render import RenderOptions
from server.sim.terrain import build_terrain


def _fields(obj: object) -> dict[str, float]:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}  # type: ignore[arg-type]


def test_easy_turns_every_effect_off_and_campus_turns_each_on() -> None:
    assert REALISM_NAMES == ("easy", "campus") and set(PRESETS) == set(REALISM_NAMES)
    easy, campus = realism("easy"), realism("campus")
    assert easy.terrain.amplitude == 0.0
    assert easy.render_options() == RenderOptions()  # today's renderer, unchanged
    assert campus.terrain.amplitude > 0
    for group in (campus.motion, campus.optics):
        on = {k: v for k, v in _fields(group).items() if k != "mirror_drops"}
        assert all(v > 0 for v in on.values()), on  # drops: an optional defect (rain)
    assert all(v == 0 for g in (easy.motion, easy.optics) for v in _fields(g).values())
    base = RenderOptions(noise=False)
    assert campus.render_options(base).noise is False  # keeps the other options
    with pytest.raises(ValueError, match="easy, campus"):
        realism("hard")


def test_campus_is_the_default_of_the_config_the_console_and_the_eval(settings: Settings) -> None:
    assert Settings().sim.realism == "campus" == DEFAULT_REALISM
    assert settings_from_args(build_parser().parse_args(["serve"])).sim.realism == "campus"
    assert options_from_args(build_parser().parse_args(["eval"])).realism == "campus"
    assert EvalOptions().realism == "campus"
    sims = [build_sim(Settings(hardware="sim"))]
    sims.append(build_sim(Settings(hardware="sim", sim={"realism": "easy"})))  # type: ignore[arg-type]
    try:
        sim, easy = sims
        assert sim.realism.name == "campus" and sim.world.roofs.count == 1  # the lab inside
        assert sim.terrain is not None
        assert easy.terrain is None and easy.world.roofs.count == 0
        sims.append(SimHardware(world=easy.world, terrain_amplitude=2.0))  # a sweep's ground
        steep = sims[-1]
        assert steep.realism.name == "easy" and steep.terrain is not None
        campus = build_terrain(easy.world, realism("campus").terrain, seed=0)
        assert campus is not None
        assert float(np.std(steep.terrain.height)) == pytest.approx(
            2.0 * float(np.std(campus.height)), rel=1e-5
        )
    finally:
        for s in sims:
            s.close()


def test_easy_is_chosen_by_config_key_env_serve_and_eval(
    settings: Settings, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    args = build_parser().parse_args(["serve", "--sim", "--realism", "easy"])
    assert settings_from_args(args).sim.realism == "easy"
    monkeypatch.setenv("RETRACE_SIM__REALISM", "easy")
    assert Settings().sim.realism == "easy"
    monkeypatch.delenv("RETRACE_SIM__REALISM")
    toml = tmp_path / "retrace.toml"
    toml.write_text('[sim]\nrealism = "easy"\n')
    monkeypatch.setenv("RETRACE_CONFIG", str(toml))
    assert Settings().sim.realism == "easy"
    opts = options_from_args(build_parser().parse_args(["eval", "--realism", "easy"]))
    assert opts.realism == "easy"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["eval", "--realism", "hard"])
    with pytest.raises(ValueError, match="realism"):
        Settings(sim={"realism": "hard"})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="simulator"):
        settings_from_args(
            build_parser().parse_args(
                ["serve", "--robot", "/dev/ttyUSB0", "--camera", "c.toml", "--realism", "easy"]
            )
        )


def test_the_campus_simulator_has_terrain_under_robot_and_camera(settings: Settings) -> None:
    sims = {}
    for name in REALISM_NAMES:
        s = settings.model_copy(update={"sim": settings.sim.model_copy(update={"realism": name})})
        sim = build_sim(s)
        sims[name] = (sim.terrain, sim.model.terrain, sim._sim_camera.renderer)
        sim.close()
    assert sims["easy"][:2] == (None, None)
    assert sims["easy"][2].options == RenderOptions()
    terrain, model_terrain, renderer = sims["campus"]
    assert terrain is not None and model_terrain is terrain and renderer.terrain is terrain
    assert renderer.options.motion == realism("campus").motion
    assert renderer.options.optics == realism("campus").optics


def test_the_render_bench_times_campus_frames_in_the_same_run() -> None:
    from server.commands.bench_render import bench_render

    b = bench_render(frames=2)
    assert b.frames == 2 and b.render_ms > 0 and 0 < b.campus_ms <= b.campus_p90_ms
    assert 0 < b.indoor_ms <= b.indoor_p90_ms


def test_sim_render_takes_the_preset(tmp_path: Path) -> None:
    import cv2
    import numpy as np

    from server.cli import main

    frames = {}
    for name in REALISM_NAMES:
        out = tmp_path / f"{name}.png"
        argv = ["sim", "render", "--world", "plaza", "--pose=10,-10,30", "--condition",
                "09:14-sunny", "--realism", name, "-o", str(out)]  # fmt: skip
        assert main(argv) == 0
        frames[name] = cv2.imread(str(out)).astype(np.int16)
    assert np.abs(frames["campus"] - frames["easy"]).mean() > 2.0  # tilt, flare, dirt
