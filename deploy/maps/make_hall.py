#!/usr/bin/env python3
"""Writes `hall.pgm` + `hall.yaml`, the default map of `bvip up`: a 20 m x 8 m hall at 5 cm per cell,
with 0.2 m walls, a cabinet against the south wall, a table against the north wall and a pillar: an
open hall where a guided walk has long straight stretches and obstacles to keep clear of. (A version
with a partition and a 2.8 m doorway was tried first: the fastest volunteer got stuck with the leash
wrapped round the doorway's corner, the MPC issue's known weakness at turns, so the default map does not
start there.) Made for this project (no third-party data). Standard library only:

    python3 deploy/maps/make_hall.py        # rewrites the two files next to this script
"""
from pathlib import Path

RES_M = 0.05
WIDTH_M, HEIGHT_M = 20.0, 8.0
FREE, OCCUPIED = 254, 0

# Obstacles as (x0, y0, x1, y1) rectangles in metres, map frame (origin at the lower-left corner).
WALL_M = 0.2
OBSTACLES = [
    (0.0, 0.0, WIDTH_M, WALL_M),                      # south wall
    (0.0, HEIGHT_M - WALL_M, WIDTH_M, HEIGHT_M),      # north wall
    (0.0, 0.0, WALL_M, HEIGHT_M),                     # west wall
    (WIDTH_M - WALL_M, 0.0, WIDTH_M, HEIGHT_M),       # east wall
    (6.0, WALL_M, 7.5, 1.2),                          # cabinet against the south wall
    (11.5, 6.6, 13.5, HEIGHT_M - WALL_M),             # table against the north wall
    (15.0, 2.2, 15.4, 2.6),                           # a pillar
]


def main() -> None:
    here = Path(__file__).resolve().parent
    w, h = round(WIDTH_M / RES_M), round(HEIGHT_M / RES_M)
    rows = []
    for r in range(h):  # PGM rows run top (north) to bottom (south)
        y = (h - 1 - r + 0.5) * RES_M
        row = bytearray()
        for c in range(w):
            x = (c + 0.5) * RES_M
            hit = any(x0 <= x < x1 and y0 <= y < y1 for x0, y0, x1, y1 in OBSTACLES)
            row.append(OCCUPIED if hit else FREE)
        rows.append(bytes(row))
    (here / "hall.pgm").write_bytes(b"P5\n# bvip-guide default hall (deploy/maps/make_hall.py)\n"
                                    + f"{w} {h}\n255\n".encode() + b"".join(rows))
    (here / "hall.yaml").write_text(
        "# The default map of `bvip up` (made by deploy/maps/make_hall.py): a 20 m x 8 m hall.\n"
        "image: hall.pgm\n"
        f"resolution: {RES_M}\n"
        "origin: [0.0, 0.0, 0.0]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
        "mode: trinary\n")


if __name__ == "__main__":
    main()
