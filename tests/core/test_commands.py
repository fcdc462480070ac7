"""`retrace match`, `retrace unwarp` and `retrace bench` (through the real CLI entry)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from server.cli import main
from server.commands import bench
from tests.core.synthetic import FeatureWorld

DATA = Path(__file__).parent / "data"


def _pyomniunwarp_example() -> Path:
    pyomniunwarp = pytest.importorskip("pyomniunwarp")
    return Path(pyomniunwarp.__file__).parent / "data" / "example.jpg"


def test_match_unwarped_prints_one_json_object_per_current(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    world = FeatureWorld.random(1)
    ref = world.panorama(3.0, 0.0, 0.0)
    paths = []
    for k in (0, 7, -15):
        path = tmp_path / f"cur{k}.png"
        cv2.imwrite(str(path), np.roll(ref, k, axis=1))
        paths.append(str(path))
    cv2.imwrite(str(tmp_path / "ref.png"), ref)
    assert main(["match", str(tmp_path / "ref.png"), *paths, "--unwarped", "--json"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["current"] for r in lines] == paths
    assert [round(r["shift_deg"]) for r in lines] == [0, 7, -15]
    assert all(set(r) == {"current", "shift_deg", "peak", "variance_deg2"} for r in lines)
    assert all(r["peak"] > 0.99 and r["variance_deg2"] > 0 for r in lines)


def test_match_raw_frames_through_a_camera_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    example = _pyomniunwarp_example()
    raw = cv2.imread(str(example))
    camera = DATA / "pyomniunwarp_camera.toml"
    centre = (974.3, 545.9)
    rotated = cv2.warpAffine(raw, cv2.getRotationMatrix2D(centre, 10.0, 1.0), raw.shape[1::-1])
    cur = tmp_path / "rotated.png"
    cv2.imwrite(str(cur), rotated)
    assert main(["match", str(example), str(cur), "--camera", str(camera), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["shift_deg"] == pytest.approx(-10.0, abs=0.5)
    assert main(["match", str(example), str(cur), "--camera", str(camera)]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"{cur}: shift -") and "peak" in text and "deg^2" in text


def test_match_reports_bad_input_clearly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit):
        main(["match", "a.png", "b.png", "--camera", "c.toml", "--unwarped"])  # exclusive
    assert main(["match", str(tmp_path / "missing.png"), "x.png", "--unwarped"]) == 2
    assert "cannot read image" in capsys.readouterr().err
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    cv2.imwrite(str(a), np.zeros((20, 360), np.uint8))
    cv2.imwrite(str(b), np.zeros((20, 180), np.uint8))
    assert main(["match", str(a), str(b), "--unwarped"]) == 2
    assert "the reference is 360x20" in capsys.readouterr().err
    assert main(["match", str(a), str(a), "--unwarped", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["shift_deg"] is None  # flat: no peak


def test_unwarp_writes_the_panorama(tmp_path: Path) -> None:
    out = tmp_path / "pano.png"
    example = _pyomniunwarp_example()
    camera = DATA / "pyomniunwarp_camera.toml"
    assert main(["unwarp", str(example), "--camera", str(camera), "-o", str(out)]) == 0
    pano = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert pano.shape == (70, 360) and pano.dtype == np.uint8 and pano.std() > 10
    norm = tmp_path / "norm.png"
    argv = ["unwarp", str(example), "--camera", str(camera), "-o", str(norm), "--normalised"]
    assert main(argv) == 0
    assert cv2.imread(str(norm), cv2.IMREAD_UNCHANGED).shape == (70, 360)


def fake_entry() -> dict[str, object]:
    return {"fake_ms": 1.5, "baselines": {"fake_baseline_ms": 3.0}}


def broken_entry() -> dict[str, object]:
    raise RuntimeError("camera unplugged")


def test_bench_registry_merges_entries_and_reports_failures(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(
        bench,
        "BENCHMARKS",
        (
            ("fake", "tests.core.test_commands:fake_entry"),
            ("broken", "tests.core.test_commands:broken_entry"),
            ("again", "tests.core.test_commands:fake_entry"),
        ),
    )
    assert main(["bench", "--json"]) == 1
    result = json.loads(capsys.readouterr().out)
    assert result["fake_ms"] == 1.5
    assert result["baselines"] == {"fake_baseline_ms": 3.0}
    assert "camera unplugged" in result["errors"]["broken"]
    assert "already used" in result["errors"]["again"]
    assert main(["bench", "--json", "--only", "fake"]) == 0
    assert "errors" not in json.loads(capsys.readouterr().out)
    assert main(["bench", "--only", "nope"]) == 2


def _has(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def test_core_bench_reports_the_issue_figures() -> None:
    result = bench.core_benchmarks(quick=True)
    required = {"preprocess_ms", "icc11_ms", "update_ms", "replay_fps", "baselines"}
    assert required <= set(result)
    same_maths = {"icc11_scipy_fft_ms"} | ({"icc11_pyfftw_ms"} if _has("pyfftw") else set())
    previous = {
        "preprocess_previous_ms", "icc11_previous_ms", "update_previous_ms",
        "update_previous_cpu_ms", "replay_previous_fps", "replay_previous_cpu_fps",
    }
    assert set(result["baselines"]) == (
        {"icc11_spatial_ms", "icc11_numpy_fft_ms"} | same_maths | previous
    )
    assert all(v > 0 for k, v in result.items() if k != "baselines")
    assert all(v > 0 for v in result["baselines"].values())
    # the previous path over the current one, same run, CPU time
    assert result["update_speedup"] == pytest.approx(
        result["baselines"]["update_previous_cpu_ms"] / result["update_cpu_ms"], rel=0.01
    )
    assert result["replay_speedup"] == pytest.approx(
        result["replay_cpu_fps"] / result["baselines"]["replay_previous_cpu_fps"], rel=0.01
    )
    fastest = min(result["baselines"][k] for k in same_maths)
    assert result["icc11_ratio_to_best"] == pytest.approx(result["icc11_ms"] / fastest, rel=0.01)
    # the spatial baseline does ~40x the arithmetic of the FFT path
    assert result["baselines"]["icc11_spatial_ms"] > result["icc11_ms"]
