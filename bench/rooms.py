"""Furnished rooms for the quality suite: furniture against walls, shelves, thin legs, clutter and contacts.

The bunny and dragon rooms hold one model in an empty box; real interiors are mostly furniture: a sofa
a few centimetres from the wall, a table on thin legs, books on shelves, a cabinet on short feet, boxes
stacked in a corner, cups on a table.  Those are where screen-space AO errs most (the occluder under or
behind another surface, the narrow gap, the thin leg), so the suite has two such rooms, built here from
boxes and cylinders (metres, +y up, the floor at y = 0), deterministic (no random state):

* ``living-room`` (5.0 x 4.4 x 2.6 m): a sofa against the back wall, a rug and a coffee table with
  cups and a book stack, an armchair, a bookshelf against the left wall, a sideboard on feet against
  the right wall, a floor lamp, a ball and a basket on the floor;
* ``study`` (4.2 x 3.8 x 2.5 m): a desk against the back wall with a monitor, a chair on a
  five-spoke base, two bookshelves against the left wall, boxes stacked in a corner, a stool, a bin, a
  radiator under a window sill, a bench with shoes under it.

The quality suite gives each room four views (``quality_suite.FURNISHED_VIEWS``): ``across``
(standing, the room seen across), ``diagonal`` (from a corner), ``low`` (a seated eye under the table
tops) and ``close`` (about a metre from the contacts under and behind the furniture).
"""

from __future__ import annotations

import numpy as np
import trimesh

#: Thickness of the walls, floor and ceiling slabs (m).
WALL = 0.1
#: Gap between furniture set "against" a wall and the wall (m): real furniture stands a few cm off.
WALL_GAP = 0.03
#: Triangle sections of the cylinders (legs, cups, lamp): enough for 320 x 180 views.
CYLINDER_SECTIONS = 24


def box(lo, hi) -> trimesh.Trimesh:
    """The axis-aligned box from corner ``lo`` to corner ``hi``."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def cylinder(x: float, z: float, y0: float, y1: float, radius: float) -> trimesh.Trimesh:
    """An upright closed cylinder of ``radius`` on (x, z) from height ``y0`` to ``y1``."""
    turn = trimesh.transformations.rotation_matrix(-np.pi / 2, (1.0, 0.0, 0.0))  # its axis z -> +y
    place = trimesh.transformations.translation_matrix((x, (y0 + y1) / 2, z))
    return trimesh.creation.cylinder(radius=radius, height=y1 - y0, sections=CYLINDER_SECTIONS,
                                     transform=place @ turn)


def shell(half_x: float, half_z: float, height: float) -> list:
    """Floor, ceiling and four walls around the interior x in [-half_x, half_x], z in [-half_z, half_z]."""
    h, d, t, y = half_x, half_z, WALL, height
    return [box((-h - t, -t, -d - t), (h + t, 0.0, d + t)), box((-h - t, y, -d - t), (h + t, y + t, d + t)),
            box((-h - t, 0.0, -d - t), (h + t, y, -d)), box((-h - t, 0.0, d), (h + t, y, d + t)),
            box((-h - t, 0.0, -d), (-h, y, d)), box((h, 0.0, -d), (h + t, y, d))]


def legs(x0, z0, x1, z1, y_top, side: float, inset: float = 0.0) -> list:
    """Four square legs ``side`` wide under the rectangle (x0, z0)-(x1, z1), from the floor to ``y_top``."""
    out = []
    for x in (x0 + inset, x1 - inset - side):
        for z in (z0 + inset, z1 - inset - side):
            out.append(box((x, 0.0, z), (x + side, y_top, z + side)))
    return out


def table(x0, z0, x1, z1, height: float, *, top: float = 0.03, leg: float = 0.04) -> list:
    """A table: a top ``top`` thick on four legs ``leg`` wide set 3 cm in from its corners."""
    return [box((x0, height - top, z0), (x1, height, z1)), *legs(x0, z0, x1, z1, height - top, leg, 0.03)]


def chair(x: float, z: float, facing: float) -> list:
    """A chair centred on (x, z): seat 0.45 m high on thin legs, its back on the side away from ``facing``
    (+1: it faces +z, -1: -z)."""
    w = 0.44
    back_z = z - facing * w / 2
    back = box((x - w / 2, 0.45, min(back_z, back_z + facing * 0.04)),
               (x + w / 2, 0.9, max(back_z, back_z + facing * 0.04)))
    return [*table(x - w / 2, z - w / 2, x + w / 2, z + w / 2, 0.45, top=0.04, leg=0.03), back]


def books(x0: float, x1: float, y: float, z0: float, depth: float, heights, *, gap: float = 0.0) -> list:
    """Upright books standing on the shelf at height ``y`` from x0 toward x1: widths and heights cycle
    through fixed lists; ``gap`` leaves room between groups of five."""
    widths = (0.03, 0.045, 0.025, 0.05, 0.035, 0.04, 0.03)
    out, x, n = [], x0, 0
    while True:
        w, h = widths[n % len(widths)], heights[n % len(heights)]
        if x + w > x1:
            return out
        out.append(box((x, y, z0), (x + w, y + h, z0 + depth * (0.8 if n % 3 else 0.95))))
        x += w + (gap if n % 5 == 4 else 0.002)
        n += 1


def bookshelf(x0: float, z0: float, x1: float, z1: float, height: float, shelves: int, *,
              fill: float = 0.8) -> list:
    """An open bookshelf (sides, top, back panel, ``shelves`` boards) with books on every board but the top,
    their row along x; ``fill`` is the share of each board's length the books take."""
    t = 0.02
    out = [box((x0, 0.0, z0), (x0 + t, height, z1)), box((x1 - t, 0.0, z0), (x1, height, z1)),
           box((x0, 0.0, z0), (x1, height, z0 + 0.01))]  # back panel on the z0 side
    step = height / shelves
    for k in range(shelves + 1):
        y = min(k * step, height - t)
        out.append(box((x0 + t, y, z0), (x1 - t, y + t, z1)))
        if k < shelves:  # books on every board but the top
            heights = (0.22, 0.26, 0.19, 0.24, 0.28, 0.2)[k % 3:] + (0.23, 0.21)
            out += books(x0 + t + 0.01, x0 + t + 0.01 + fill * (x1 - x0 - 2 * t), y + t, z0 + 0.015,
                         (z1 - z0) - 0.03, [min(h, step - 0.04) for h in heights], gap=0.05)
    return out


def turned(parts: list, quarter_turns: int, about=(0.0, 0.0)) -> list:
    """``parts`` turned by ``quarter_turns`` x 90 degrees about the vertical axis through (x, z) = ``about``."""
    angle = np.pi / 2 * quarter_turns
    move = (trimesh.transformations.translation_matrix((about[0], 0.0, about[1]))
            @ trimesh.transformations.rotation_matrix(angle, (0.0, 1.0, 0.0))
            @ trimesh.transformations.translation_matrix((-about[0], 0.0, -about[1])))
    return [p.copy().apply_transform(move) for p in parts]


def sofa(x0: float, x1: float, z_back: float) -> list:
    """A sofa from x0 to x1 with its back at ``z_back`` (facing +z): a base on short feet, back, arms, cushions."""
    depth, feet = 0.9, 0.08
    out = [*legs(x0, z_back, x1, z_back + depth, feet, 0.06, 0.05),  # 6 cm feet 5 cm in from the corners
           box((x0, feet, z_back), (x1, 0.4, z_back + depth)),  # base
           box((x0, 0.4, z_back), (x1, 0.85, z_back + 0.2)),  # back
           box((x0, 0.4, z_back), (x0 + 0.18, 0.62, z_back + depth)),  # arms
           box((x1 - 0.18, 0.4, z_back), (x1, 0.62, z_back + depth))]
    seat = (x1 - x0 - 0.36) / 3
    for k in range(3):  # seat cushions with 1 cm gaps
        a = x0 + 0.18 + k * seat
        out.append(box((a + 0.005, 0.4, z_back + 0.2), (a + seat - 0.005, 0.5, z_back + depth - 0.02)))
    return out


def living_room() -> trimesh.Trimesh:
    """The ``living-room`` scene: see the module's docstring (5.0 x 4.4 x 2.6 m)."""
    hx, hz = 2.5, 2.2
    parts = shell(hx, hz, 2.6)
    parts += sofa(-1.2, 1.0, -hz + WALL_GAP)
    parts.append(box((-1.3, 0.0, -0.9), (1.1, 0.012, 0.7)))  # rug, 12 mm
    parts += table(-0.6, -0.55, 0.5, 0.05, 0.42, top=0.04, leg=0.05)  # coffee table on the rug
    parts += [cylinder(-0.3, -0.3, 0.42, 0.52, 0.04), cylinder(-0.15, -0.2, 0.42, 0.5, 0.035),  # cups
              box((0.1, 0.42, -0.4), (0.35, 0.47, -0.22)), box((0.12, 0.47, -0.38), (0.32, 0.51, -0.24))]  # books
    # An armchair right of the coffee table, facing it (-x): the sofa's pieces, one seat wide.
    armchair = turned(sofa(-0.45, 0.45, -0.45), -1)
    parts += [p.apply_translation((1.75, 0.0, -0.1)) for p in armchair]
    parts += chair(-1.25, 1.45, -1.0)  # a chair on thin legs by the front wall, facing the room (-z)
    # The bookshelf against the left wall, its back panel on the wall: built along x, turned to run along z.
    shelf = bookshelf(-0.6, -0.18, 0.6, 0.18, 1.9, 5)
    parts += [p.apply_translation((-hx + WALL_GAP + 0.18, 0.0, 0.6)) for p in turned(shelf, 1)]
    # The sideboard on 12 cm feet against the right wall, a vase and a stack of boxes on it.
    x_back = hx - WALL_GAP
    parts += [box((x_back - 0.45, 0.12, 0.6), (x_back, 0.8, 1.9)),
              *legs(x_back - 0.43, 0.62, x_back - 0.02, 1.88, 0.12, 0.04),
              cylinder(x_back - 0.22, 0.9, 0.8, 1.1, 0.07), box((x_back - 0.4, 0.8, 1.4), (x_back - 0.1, 0.9, 1.7))]
    # A floor lamp in the back-left corner, a ball and a basket on the floor.
    parts += [cylinder(-2.05, -1.75, 0.0, 0.03, 0.18), cylinder(-2.05, -1.75, 0.03, 1.55, 0.015),
              cylinder(-2.05, -1.75, 1.45, 1.75, 0.2),
              trimesh.creation.icosphere(subdivisions=3, radius=0.11).apply_translation((0.9, 0.11, 1.2)),
              cylinder(-1.6, 1.5, 0.0, 0.35, 0.2)]
    return concatenate(parts)


def study() -> trimesh.Trimesh:
    """The ``study`` scene: see the module's docstring (4.2 x 3.8 x 2.5 m)."""
    hx, hz = 2.1, 1.9
    parts = shell(hx, hz, 2.5)
    z_wall = -hz + WALL_GAP
    parts += table(-0.9, z_wall, 0.7, z_wall + 0.75, 0.74, leg=0.05)  # desk
    parts += [box((-0.85, 0.1, z_wall), (-0.45, 0.69, z_wall + 0.6)),  # drawer unit under the desk, on 10 cm feet
              *legs(-0.84, z_wall + 0.02, -0.46, z_wall + 0.58, 0.1, 0.03),
              box((-0.2, 0.74, z_wall + 0.1), (0.2, 0.76, z_wall + 0.3)),  # monitor foot, stem, screen
              box((-0.02, 0.76, z_wall + 0.18), (0.02, 0.95, z_wall + 0.22)),
              box((-0.35, 0.95, z_wall + 0.15), (0.35, 1.33, z_wall + 0.18)),
              box((0.3, 0.74, z_wall + 0.45), (0.55, 0.78, z_wall + 0.65))]  # a closed book on the desk
    # The chair: a seat on a column and a five-spoke base on the floor, facing the desk.
    cx, cz = -0.1, z_wall + 1.05
    parts += [cylinder(cx, cz, 0.06, 0.45, 0.03), box((cx - 0.24, 0.45, cz - 0.23), (cx + 0.24, 0.52, cz + 0.23)),
              box((cx - 0.23, 0.52, cz + 0.2), (cx + 0.23, 1.0, cz + 0.25))]
    for k in range(5):
        a = 2 * np.pi * k / 5
        spoke = box((0.0, 0.04, -0.02), (0.3, 0.07, 0.02))
        spoke.apply_transform(trimesh.transformations.rotation_matrix(a, (0.0, 1.0, 0.0)))
        parts += [spoke.apply_translation((cx, 0.0, cz)),
                  trimesh.creation.icosphere(subdivisions=1, radius=0.025).apply_translation(
                      (cx + 0.28 * np.cos(a), 0.025, cz - 0.28 * np.sin(a)))]
    # Two bookshelves against the left wall.
    for z in (-0.9, 0.35):
        shelf = bookshelf(-0.55, -0.16, 0.55, 0.16, 2.0, 6, fill=0.7 if z < 0 else 0.9)
        parts += [p.apply_translation((-hx + WALL_GAP + 0.16, 0.0, z)) for p in turned(shelf, 1)]
    # Boxes stacked in the front-right corner, a stool and a bin.
    parts += [box((hx - 0.65, 0.0, hz - 0.55), (hx - WALL_GAP, 0.4, hz - WALL_GAP)),
              box((hx - 0.6, 0.4, hz - 0.5), (hx - 0.15, 0.7, hz - 0.1)),
              box((hx - 0.95, 0.0, hz - 0.45), (hx - 0.68, 0.25, hz - 0.12)),
              *table(0.9, 0.2, 1.25, 0.55, 0.5, top=0.04, leg=0.03), cylinder(0.85, -1.3, 0.0, 0.32, 0.14)]
    # The radiator under the window sill on the right wall, a bench with two shoes under it by the front wall.
    x_wall = hx - 0.05
    parts += [box((x_wall - 0.08, 0.15, -1.3), (x_wall, 0.75, -0.2)), box((x_wall - 0.2, 0.9, -1.5), (hx, 0.94, 0.0)),
              *table(-1.2, hz - 0.45, 0.2, hz - WALL_GAP, 0.45, top=0.05, leg=0.05),
              box((-0.9, 0.0, hz - 0.35), (-0.62, 0.1, hz - 0.25)), box((-0.55, 0.0, hz - 0.36), (-0.27, 0.1, hz - 0.26))]
    return concatenate(parts)


def concatenate(parts) -> trimesh.Trimesh:
    """One unprocessed mesh of ``parts`` (vertices kept as they are)."""
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    vertices = np.concatenate([np.asarray(p.vertices, dtype=np.float64) for p in parts])
    faces = np.concatenate([np.asarray(p.faces, dtype=np.int64) + o for p, o in zip(parts, offsets)])
    return trimesh.Trimesh(vertices, faces, process=False)


#: The furnished rooms by suite name.
ROOMS = {"living-room": living_room, "study": study}
