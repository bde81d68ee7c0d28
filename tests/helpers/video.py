"""Small videos whose frames say which source frame they are (for ingest tests)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wildbench.core.sequence import Sequence

W, H = 64, 48


def make_video(path: Path, n: int = 90, rate: int = 30, codec: str = "mpeg4", options: dict | None = None,
               fmt: str | None = None, size: tuple[int, int] = (W, H)) -> Path:
    """A video whose frame i shows i in base 5 as three grey stripes (so the index can be read back)."""
    import av

    with av.open(str(path), "w", format=fmt, options=options or {}) as container:
        stream = container.add_stream(codec, rate=rate)
        stream.width, stream.height = size
        stream.pix_fmt = "yuvj420p" if codec == "mjpeg" else "yuv420p"
        if codec == "mpeg4":
            stream.options = {"qscale": "2"}
        for i in range(n):
            frame = av.VideoFrame.from_ndarray(stripes(i, size), format="rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


def stripes(i: int, size: tuple[int, int]) -> np.ndarray:
    image = np.zeros((size[1], size[0], 3), np.uint8)
    third = size[0] // 3
    for d in range(3):
        image[:, d * third:(d + 1) * third] = 60 * ((i // 5 ** d) % 5)
    return image


def source_index(seq: Sequence, i: int) -> int:
    """Which source frame frame ``i`` of an ingest of :func:`make_video` shows."""
    image = seq.read_image(i)
    third = image.shape[1] // 3
    digits = [int(round(image[:, d * third + third // 4:(d + 1) * third - third // 4].mean() / 60)) for d in range(3)]
    return digits[0] + 5 * digits[1] + 25 * digits[2]


