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
