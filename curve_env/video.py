"""Write rendered frames to .mp4 (imageio's ffmpeg plugin) or .gif (imageio's pillow plugin).

imageio is part of the `render` extra and is imported lazily.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

SUFFIXES = (".mp4", ".gif")


def _import_imageio():
    try:
        import imageio.v2 as iio2
        import imageio.v3 as iio3
    except ImportError as err:
        raise ImportError(
            "imageio is needed for video: pip install 'curve_env[render]'", name="imageio"
        ) from err
    return iio2, iio3


def _checked(frame: NDArray, index: int, shape: tuple[int, ...] | None) -> NDArray[np.uint8]:
    frame = np.asarray(frame)
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(
            f"frames[{index}] must be (H, W, 3) uint8, got shape {frame.shape} dtype {frame.dtype}"
        )
    if shape is not None and frame.shape != shape:
        raise ValueError(f"frames[{index}] has shape {frame.shape}, earlier frames {shape}")
    return frame


def write_video(frames: Iterable[NDArray[np.uint8]], path: str | Path, fps: int = 20) -> Path:
    """Write `frames`, each (H, W, 3) uint8, to `path` at `fps` [1/s]; returns the path.

    The format follows the suffix: ".mp4" (H.264, odd sizes padded to even) or ".gif" (loops).
    Frames are consumed one at a time, so a generator of frames is fine.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f"path must end in one of {SUFFIXES}, got {str(path)!r}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    iio2, iio3 = _import_imageio()

    shape = None
    count = 0
    if suffix == ".mp4":
        # yuv420p needs even sizes; pad rather than let ffmpeg rescale
        writer = iio2.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                 pixelformat="yuv420p", macro_block_size=1)
    else:
        writer = iio3.imopen(path, "w", plugin="pillow")
    try:
        for count, frame in enumerate(frames, start=1):
            frame = _checked(frame, count - 1, shape)
            shape = frame.shape
            if suffix == ".mp4":
                pad_h, pad_w = frame.shape[0] % 2, frame.shape[1] % 2
                if pad_h or pad_w:
                    frame = np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)), mode="edge")
                writer.append_data(frame)
            else:
                writer.write(frame, is_batch=False, duration=1000.0 / fps, loop=0)
    finally:
        writer.close()
    if count == 0:
        path.unlink(missing_ok=True)
        raise ValueError("write_video needs at least one frame, got none")
    return path
