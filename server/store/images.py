"""Compact, lossless encodings of greyscale panoramas for the route database."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

CODECS: tuple[str, ...] = ("png", "raw", "jpeg:Q", "webp:Q")
"""``"png"`` and ``"raw"`` are lossless; ``"jpeg:Q"`` / ``"webp:Q"`` are lossy with quality
Q in 1..100 (used for compact reference sets; teaching frames and run samples stay lossless)."""


def _quality(codec: str) -> tuple[str, int]:
    kind, _, q = codec.partition(":")
    if kind not in ("jpeg", "webp") or not q.isdigit() or not 1 <= int(q) <= 100:
        raise ValueError(f"codec must be one of {CODECS} (Q in 1..100), got {codec!r}")
    return kind, int(q)


def encode_image(image: NDArray[np.uint8], codec: str = "png") -> bytes:
    """Encode a `(H, W) uint8` panorama.

    ``"png"`` is lossless and compact; ``"raw"`` is the C-order bytes
    with a 4-byte big-endian height and width header.
    """
    arr = np.asarray(image)
    if arr.dtype != np.uint8 or arr.ndim != 2:
        raise ValueError(f"image must be a (H, W) uint8 array, got {arr.dtype} {arr.shape}")
    if codec == "png":
        # zlib level 3: within 3 % of level 9's size on panoramas, 10x faster
        ok, buf = cv2.imencode(".png", np.ascontiguousarray(arr), [cv2.IMWRITE_PNG_COMPRESSION, 3])
        if not ok:  # pragma: no cover - opencv never fails on a valid uint8 image
            raise ValueError("PNG encoding failed")
        return bytes(buf.tobytes())
    if codec == "raw":
        h, w = (int(n) for n in arr.shape)
        return h.to_bytes(4, "big") + w.to_bytes(4, "big") + np.ascontiguousarray(arr).tobytes()
    kind, quality = _quality(codec)
    flag = cv2.IMWRITE_JPEG_QUALITY if kind == "jpeg" else cv2.IMWRITE_WEBP_QUALITY
    ok, buf = cv2.imencode("." + kind, np.ascontiguousarray(arr), [flag, quality])
    if not ok:  # pragma: no cover
        raise ValueError(f"{kind} encoding failed")
    return bytes(buf.tobytes())


def decode_image(blob: bytes, codec: str = "png") -> NDArray[np.uint8]:
    """Inverse of `encode_image`: a `(H, W) uint8` array."""
    if codec == "png" or codec.startswith(("jpeg:", "webp:")):
        if codec != "png":
            _quality(codec)
        arr = cv2.imdecode(np.frombuffer(blob, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
        if arr is None or arr.ndim != 2:
            raise ValueError(f"blob is not a greyscale {codec.split(':')[0]} image")
        return np.asarray(arr, dtype=np.uint8)
    if codec == "raw":
        h = int.from_bytes(blob[:4], "big")
        w = int.from_bytes(blob[4:8], "big")
        if len(blob) != 8 + h * w:
            raise ValueError(f"raw blob length {len(blob)} does not match {h}x{w}")
        return np.frombuffer(blob, dtype=np.uint8, offset=8).reshape(h, w).copy()
    raise ValueError(f"codec must be one of {CODECS}, got {codec!r}")
