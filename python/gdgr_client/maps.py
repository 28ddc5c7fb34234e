"""gdgr's maps as ASCII (``#`` wall, ``.`` free), without Gymnasium: what the wrapper and
``python/bench.py`` both read."""

from __future__ import annotations

from collections.abc import Sequence

#: gdgr's ``four_rooms`` map (``policies/four_rooms/policy.json``, ``maze_ascii``): ``#`` wall,
#: ``.`` free; row 0 is the top (largest y).
FOUR_ROOMS_ASCII: tuple[str, ...] = (
    "###########",
    "#....#....#",
    "#.........#",
    "#....#....#",
    "#....#....#",
    "##.#####.##",
    "#....#....#",
    "#....#....#",
    "#.........#",
    "#....#....#",
    "###########",
)

Cell = tuple[int, int]


def rows(ascii_map: str | Sequence[str]) -> list[str]:
    rows = ascii_map.split() if isinstance(ascii_map, str) else [r.strip() for r in ascii_map]
    rows = [r for r in rows if r]
    if not rows:
        raise ValueError("maze map: no rows")
    for i, r in enumerate(rows):
        if len(r) != len(rows[0]):
            raise ValueError(
                f"maze map: row {i} has {len(r)} columns, row 0 has {len(rows[0])}"
            )
        bad = set(r) - {"#", "."}
        if bad:
            raise ValueError(
                f"maze map: row {i}, column {r.index(min(bad))}: {min(bad)!r} is neither '#' nor '.'"
            )
    return rows


def free_cells(ascii_map: str | Sequence[str] = FOUR_ROOMS_ASCII) -> list[Cell]:
    """Every free cell ``(column, row)``, row by row (``gdgr_core::Maze::free_cells``)."""
    return [(x, y) for y, r in enumerate(rows(ascii_map)) for x, c in enumerate(r) if c == "."]
