"""Writing pictures of episodes: PNG without any dependency (zlib and struct), GIF and MP4 through
imageio when it is installed (``pip install 'fistd[test]'`` or ``pip install imageio
imageio-ffmpeg``)."""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def write_png(path: str | Path, rgb: np.ndarray) -> None:
    """Writes an ``(H, W, 3)`` uint8 image as an 8-bit RGB PNG."""
    a = np.ascontiguousarray(rgb, dtype=np.uint8)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"an RGB image must have shape (H, W, 3), got {a.shape}")
    h, w, _ = a.shape
    raw = b"".join(b"\x00" + a[y].tobytes() for y in range(h))  # filter type 0 on every row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data))
            + kind
            + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
        )

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
    Path(path).write_bytes(png)


def save_frames(path: str | Path, frames: Sequence[np.ndarray], fps: int = 4) -> None:
    """``.png``: the last frame; ``.gif`` / ``.mp4``: every frame (needs imageio)."""
    path = Path(path)
    if not frames:
        raise ValueError("no frames to save")
    suffix = path.suffix.lower()
    if suffix == ".png":
        write_png(path, frames[-1])
        return
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"pictures are saved as .png, .gif or .mp4, got {path.name}")
    import imageio.v3 as iio

    if suffix == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000 / fps, loop=0)
    else:
        iio.imwrite(path, np.stack(frames), fps=fps)
