"""A tag as text lines, for the formats that keep it in comments (PLY headers, OBJ): the
tag's JSON cut into short ``meshprep <chunk>`` lines, and read back. Used by the readers and
writers (:mod:`meshprep.io`) and by :mod:`meshprep.export`, which makes the tags."""

from __future__ import annotations

import json
from collections.abc import Sequence

from meshprep.errors import MeshprepError

#: Characters of JSON per header/comment line (PLY and OBJ readers keep lines short).
LINE_CHUNK = 200
TAG_PREFIX = "meshprep "


def tag_lines(tags: dict) -> list[str]:
    """The tag as ``meshprep <chunk>`` lines (compact JSON cut into short pieces)."""
    text = json.dumps(tags, separators=(",", ":"))
    return [TAG_PREFIX + text[i:i + LINE_CHUNK] for i in range(0, len(text), LINE_CHUNK)]


def parse_tag_lines(lines: Sequence[str]) -> dict | None:
    """Read back the tag from comment lines (those starting ``meshprep ``), or None."""
    chunks = [line[len(TAG_PREFIX):] for line in lines if line.startswith(TAG_PREFIX)]
    if not chunks:
        return None
    try:
        return json.loads("".join(chunks))
    except json.JSONDecodeError as error:
        raise MeshprepError(f"meshprep tag comments are not valid JSON ({error})") from error
