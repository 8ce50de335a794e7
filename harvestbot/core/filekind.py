"""What kind of file a path holds, told from its first bytes, so that a file of the wrong kind is
named as such ("map.png is a PNG image") instead of failing deep inside a parser.

Binary formats are recognised by their magic numbers; harvestbot's YAML files by their
``format:`` line (``harvestbot-scene/1``, ``harvestbot-map/1``, ``harvestbot-farm/1``), LCAS
tmap2 maps by their ``pointset:``/``metric_map:`` keys. Anything else is None (unknown: let the
parser say what is wrong).
"""

from __future__ import annotations

import re
from pathlib import Path

#: Magic numbers at the start of a file, and what to call the file.
_MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"\x89PNG\r\n\x1a\n", "a PNG image"),
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"GIF8", "a GIF image"),
    (b"II*\x00", "a TIFF image"),
    (b"MM\x00*", "a TIFF image"),
    (b"BM", "a BMP image"),
    (b"SQLite format 3\x00", "an SQLite database (harvest records?)"),
    (b"\x89MCAP", "an MCAP recording"),
    (b"%PDF", "a PDF document"),
    (b"PK\x03\x04", "a ZIP archive"),
    (b"\x1f\x8b", "a gzip archive"),
)
#: Our YAML formats by their ``format:`` value.
FORMATS = {
    "harvestbot-scene/1": "a scene file",
    "harvestbot-map/1": "a map file",
    "harvestbot-farm/1": "a farm file",
}
_FORMAT_LINE = re.compile(rb"^format:\s*['\"]?([\w./-]+)", re.MULTILINE)
_TMAP2_KEY = re.compile(rb"^(pointset|metric_map):", re.MULTILINE)
_SNIFF_BYTES = 64 * 1024


def file_kind(path: str | Path) -> str | None:
    """ "a PNG image", "a map file", ... for a recognised file; None if unknown or unreadable."""
    try:
        with open(path, "rb") as f:
            head = f.read(_SNIFF_BYTES)
    except OSError:
        return None
    for magic, kind in _MAGIC:
        if head.startswith(magic):
            return kind
    if b"\x00" in head:
        return "a binary file"
    m = _FORMAT_LINE.search(head)
    if m is not None:
        name = m.group(1).decode("ascii", "replace")
        return FORMATS.get(name, f"a file of format {name!r}")
    if _TMAP2_KEY.search(head):
        return "an LCAS tmap2 map"
    return None


def wrong_kind(path: str | Path, expected: str, accepted: tuple[str, ...]) -> str | None:
    """The message for a file that is not one of ``accepted`` kinds (None when it may be one):
    ``expected a scene file; map.png is a PNG image``."""
    kind = file_kind(path)
    if kind is None or kind in accepted:
        return None
    return f"expected {expected}; {Path(path).name} is {kind}"
