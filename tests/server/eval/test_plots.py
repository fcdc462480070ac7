"""Every plot writer produces a readable PNG of a sensible size."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.eval import plots


def read_png(path: Path) -> np.ndarray:
    import matplotlib.image as mpimg

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return mpimg.imread(path)


def run_line(method: str, offset: float) -> plots.RunLine:
    s = np.linspace(0, 50, 200)
    xy = np.stack([s, np.full_like(s, offset)], axis=1)
    lat = np.full_like(s, offset)
    wp = np.array([10.0, 20.0, 30.0])
    return plots.RunLine(method, "09:14-sunny", xy, s, lat, wp, np.array([offset, np.nan, offset]))


def test_trajectory_and_error_plots(tmp_path: Path) -> None:
    taught = np.stack([np.linspace(0, 50, 100), np.zeros(100)], axis=1)
    runs = [run_line("zk", 0.02), run_line("matsumoto", -0.08)]
    a = plots.trajectories(
        tmp_path / "t.png",
        taught,
        runs,
        title="short",
        waypoints_xy=taught[::20],
        zoom=(25.0, 0.0, 1.0),
    )
    b = plots.error_along_route(tmp_path / "e.png", runs, title="short")
    img_a, img_b = read_png(a), read_png(b)
    assert img_a.shape[1] > img_a.shape[0] > 300
    assert img_b.shape[1] > 600
    # the curves are drawn: the image is not a single colour
    assert img_b[..., :3].std() > 0.05


def test_icc_and_convergence_plots(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    lags = np.arange(-38, 39, dtype=float)
    rows = [
        plots.IccExample(
            f"row {i}",
            rng.random((70, 180)),
            rng.random((70, 256)),
            lags,
            np.exp(-((lags - i) ** 2) / 20),
        )
        for i in range(3)
    ]
    c = plots.icc_examples(tmp_path / "icc.png", rows, title="Fig. 15")
    d = plots.fig6(
        tmp_path / "f6.png",
        np.linspace(0.5, 10, 40),
        1 / np.linspace(0.5, 10, 40),
        separation_m=1.0,
    )
    feats = rng.random((50, 2)) * 10
    refs = np.stack([np.arange(10.0), np.zeros(10)], axis=1)
    e = plots.convergence_trajectories(
        tmp_path / "f7.png",
        feats,
        refs,
        [("zk", refs + np.array([0, 0.1])), ("matsumoto", refs + np.array([0, 0.2]))],
        title="Fig. 7",
    )
    for path in (c, d, e):
        assert read_png(path).shape[0] > 200
