"""Hand-made cases shared by the lattice tests (tests/test_counting.py, tests/test_hull.py):
obstacles placed across the 3-D dam break's fill, and a cylinder tank of any size."""
from __future__ import annotations

from pathlib import Path

from parsph.config import case_from_dict

RUNS = Path(__file__).resolve().parent.parent / "runs"

OVERLAPS = {
    # rounded (not whole in dp), floating above the floor, straddling the column's edge
    "rounded-floating": [{"lo": [1.01, 0.113, 0.057], "hi": [1.459, 0.647, 0.311]}],
    # two obstacles overlapping each other and the fluid: carved once (the union)
    "two-overlapping": [{"name": "a", "lo": [0.1, 0.1, 0.0], "hi": [0.5, 0.5, 0.3]},
                        {"name": "b", "lo": [0.3, 0.3, 0.1], "hi": [0.9, 0.8, 0.5]}],
    # a thin plate (one particle thick after rounding) through the whole fluid depth,
    # open at the back
    "thin-plate": [{"lo": [0.61, 0.0, 0.0], "hi": [0.63, 0.9, 0.7]}],
    # obstacles away from the fluid: nothing carved
    "outside-fluid": [{"lo": [2.3955, 0.295, 0.0], "hi": [2.5565, 0.698, 0.161]},
                      {"lo": [2.0, 0.1, 0.6], "hi": [2.2, 0.3, 0.9]}],
}


def cylinder(dp=0.02, depth=0.15, radius=0.15, breadth=0.08, obstacles=(), layers=3,
             centre=(0.0, 0.15)):
    raw = {"particles": {"dp": dp, "hdp": 1.5},
           "tank": {"shape": "cylinder", "radius": radius, "centre": list(centre),
                    "breadth": breadth, "y_front": 0.0, "wall_layers": layers},
           "fluid": {"depth": depth}, "obstacles": list(obstacles)}
    return case_from_dict(raw, str(RUNS))


def reference_geometry(case):
    """(walls, normals, fluid) of a case composed from the whole-set geometry functions
    (geometry.fill_* / *_tank_walls, geometry3d.remove_inside), as case_setup built them
    before parsph.lattice: the reference the block enumeration is held against."""
    import numpy as np

    from parsph import geometry, geometry3d
    from parsph.derivation import lattice_extent
    from parsph.schema import tank_bottom
    tk, fl, dp = case.tank, case.fluid, case.particles.dp
    extent = lattice_extent(case)
    if tk.shape == "rectangular":
        xl = case.tank.x_left
        length, height = extent
        walls, normals = geometry.rectangular_tank_walls(
            xl, xl + length, 0.0, height, dp, tk.wall_layers, tk.closed_top)
        x_right = xl + (fl.column_width if fl.fill == "column" else length)
        fluid = geometry.fill_rectangle(xl, x_right, 0.0, fl.depth, dp)
    elif tk.shape == "circular":
        cx, cz = tk.centre
        walls, normals = geometry.circular_tank_walls(cx, cz, tk.radius, dp, tk.wall_layers)
        fluid = geometry.fill_circle(cx, cz, tk.radius, dp, (cz - tk.radius) + fl.depth)
    elif tk.shape == "box":
        length, breadth, height = extent
        lo = (tk.x_left, tk.y_front, 0.0)
        hi = (tk.x_left + length, tk.y_front + breadth, height)
        walls, normals = geometry3d.box_tank_walls(lo, hi, dp, tk.wall_layers, tk.closed_top)
        x_right = tk.x_left + (fl.column_width if fl.fill == "column" else length)
        fluid = geometry3d.fill_box(lo, (x_right, hi[1], fl.depth), dp)
    else:
        cx, cz = tk.centre
        (breadth,) = extent
        walls, normals = geometry3d.cylinder_tank_walls(
            cx, cz, tk.radius, tk.y_front, tk.y_front + breadth, dp, tk.wall_layers)
        fluid = geometry3d.fill_cylinder(cx, cz, tk.radius, tk.y_front,
                                         tk.y_front + breadth, dp,
                                         (cz - tk.radius) + fl.depth)
    for ob in case.obstacles:
        pos, nrm, lo, hi = geometry3d.obstacle_box_walls(
            ob.lo, ob.hi, dp, tk.wall_layers, floor_z=tank_bottom(case))
        walls = np.concatenate([walls, pos])
        normals = np.concatenate([normals, nrm])
        fluid = geometry3d.remove_inside(fluid, lo, hi, 0.5 * dp * (1 - 1e-9))
    return walls, normals, fluid
