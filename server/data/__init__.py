"""Data files shipped with the server."""

from pathlib import Path

#: The simulator's camera file (DESIGN section 2): a 640 x 480 raw frame.
SIM_CAMERA_FILE = Path(__file__).resolve().parent / "sim_camera.toml"
