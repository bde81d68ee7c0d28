"""Read a COLMAP database into plain values keyed by image names, so two databases can be compared."""

from __future__ import annotations

import hashlib
import sqlite3
from pathlib import Path

#: COLMAP's pair id: image_id1 * PAIR_BASE + image_id2 with image_id1 < image_id2.
PAIR_BASE = 2147483647


def database_by_name(path: str | Path) -> dict[tuple, object]:
    """Keypoints, descriptors, matches and verified geometries of ``path`` as digests keyed by image names
    (independent of the image ids the database gave them)."""
    with sqlite3.connect(str(path)) as con:
        names = dict(con.execute("select image_id, name from images"))

        def pair(pair_id: int) -> tuple[str, str]:
            second = pair_id % PAIR_BASE
            return names[(pair_id - second) // PAIR_BASE], names[second]

        digest = lambda blob: hashlib.sha256(blob or b"").hexdigest()  # noqa: E731
        out: dict[tuple, object] = {("ids", names[i]): i for i in names}
        for table in ("keypoints", "descriptors"):
            for image_id, rows, blob in con.execute(f"select image_id, rows, data from {table}"):
                out[(table, names[image_id])] = (rows, digest(blob))
        for table in ("matches", "two_view_geometries"):
            for pair_id, rows, blob in con.execute(f"select pair_id, rows, data from {table}"):
                out[(table, *pair(pair_id))] = (rows, digest(blob))
    return out
