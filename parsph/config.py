"""Case files: TOML -> the frozen dataclasses of parsph.schema, with every check that needs
more than one key (the dimension and its defaults, positions inside the tank and outside
the obstacles, names), the `--set` overrides and the reading of the file.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

from .derivation import derive, lattice_extent
from .schema import (NAME_MAX_LENGTH, NAME_PATTERN, NAME_RULE, TABLE_KEYS, LIST_SECTIONS, Case,
                     CaseError, TankSection, case_dim, tank_bottom)

# ---------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------

def _type_name(t):
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string",
            tuple: "a list"}.get(t, str(t))


def _coerce(path, value, f):
    t = f.type if isinstance(f.type, type) else {"float": float, "int": int, "bool": bool,
                                                  "str": str, "tuple": tuple}[f.type]
    md = f.metadata
    if isinstance(value, BareWord) and t is not str:
        raise CaseError(f"{path}: {str(value)!r} is not a valid value; expected "
                        f"{_type_name(t)} in TOML syntax (only string keys take a word "
                        f"without quotes)")
    if isinstance(value, BareWord):
        value = str(value)
    if t is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CaseError(f"{path}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value) and not (math.isnan(value) and math.isnan(f.default)):
            raise CaseError(f"{path}: must be finite, got {value!r}")
    elif t is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise CaseError(f"{path}: expected an integer, got {value!r}")
    elif t is bool:
        if not isinstance(value, bool):
            raise CaseError(f"{path}: expected true or false, got {value!r}")
    elif t is str:
        if not isinstance(value, str):
            raise CaseError(f"{path}: expected a string, got {value!r}")
        if md.get("choices") and value not in md["choices"]:
            raise CaseError(f"{path}: must be one of {', '.join(map(repr, md['choices']))}, "
                            f"got {value!r}")
    elif t is tuple:
        n = md.get("length")
        n = None if n == "D" else n      # checked against the dimension in case_from_dict
        if not isinstance(value, (list, tuple)) or (n and len(value) != n) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise CaseError(f"{path}: expected a list of {n} numbers, got {value!r}")
        value = tuple(float(v) for v in value)
    if md.get("positive") and not value > 0:
        raise CaseError(f"{path}: must be > 0, got {value!r}")
    if md.get("minimum") is not None and value < md["minimum"]:
        raise CaseError(f"{path}: must be >= {md['minimum']}, got {value!r}")
    return value


def _build(cls, raw, prefix):
    if not isinstance(raw, dict):
        raise CaseError(f"{prefix}: expected a table, got {raw!r}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    for k in raw:
        if k not in known:
            raise CaseError(f"{prefix}.{k}: unknown key" if prefix else f"{k}: unknown section")
    kwargs = {}
    for name, f in known.items():
        if name not in raw:
            continue
        path = f"{prefix}.{name}" if prefix else name
        if dataclasses.is_dataclass(f.default_factory if f.default_factory is not
                                    dataclasses.MISSING else None):
            kwargs[name] = _build(f.default_factory, raw[name], path)
        else:
            kwargs[name] = _coerce(path, raw[name], f)
    return cls(**kwargs)


def case_from_dict(raw: dict, source_dir: str = ".") -> Case:
    raw = dict(raw)
    raw.pop("derived", None)   # written by `parsph run` into OUT/run.toml; re-derived on load
    sections = {}
    for name, f in ((f.name, f) for f in dataclasses.fields(Case)):
        if name == "source_dir" or name not in raw:
            continue
        if name in LIST_SECTIONS:
            items = raw[name]
            if not isinstance(items, list):
                raise CaseError(f"{name}: expected an array of tables ([[{name}]])")
            sections[name] = tuple(_build(LIST_SECTIONS[name], it, f"{name}[{i}]")
                                   for i, it in enumerate(items))
        else:
            sections[name] = _build(f.default_factory, raw[name], name)
    for k in raw:
        if k not in {f.name for f in dataclasses.fields(Case)} or k == "source_dir":
            raise CaseError(f"{k}: unknown section")
    case = Case(**sections, source_dir=str(source_dir))
    for key in TABLE_KEYS:          # motion tables: resolved once, at load
        table = getattr(case.motion, key)
        if table.file and not Path(table.file).is_absolute():
            case = dataclasses.replace(case, motion=dataclasses.replace(
                case.motion, **{key: dataclasses.replace(
                    table, file=str((Path(source_dir) / table.file).resolve()))}))
    if math.isnan(case.tank.x_left):   # default: centred on x = 0, written out explicitly
        case = dataclasses.replace(case, tank=dataclasses.replace(
            case.tank, x_left=-0.5 * case.tank.length))
    _check_text(case)
    case = _resolve_dimension(case, raw)
    _check_inside_tank(case)
    _check_outside_obstacles(case)
    derive(case)  # validates the combination of keys
    return case


MOTION_3D_ONLY = ("rotation_x_table", "rotation_x", "rotation_z_table", "rotation_z",
                  "translation_y")


def _resolve_dimension(case: Case, raw: dict) -> Case:
    """Fill in the dimension-dependent defaults (gravity, pivot, the y of the tank, probes
    and gauges) and check that vectors have D components and that 2-D cases use no 3-D
    key."""
    dim = case_dim(case)
    ph, m, tk = case.physics, case.motion, case.tank
    def given(section, key):
        return key in (raw.get(section) or {})

    if dim == 3 and not given("physics", "gravity"):
        ph = dataclasses.replace(ph, gravity=(0.0, 0.0, -9.81))
    if dim == 3 and not given("motion", "pivot"):
        m = dataclasses.replace(m, pivot=(0.0, 0.0, 0.0))
    for path, value in (("physics.gravity", ph.gravity), ("motion.pivot", m.pivot)):
        if len(value) != dim:
            raise CaseError(f"{path}: expected {dim} numbers for a {dim}-D case "
                            f"(tank.shape = {tk.shape!r}), got {list(value)}")
    if dim == 2:
        # a 2-D tank has no breadth: these keys would be ignored. A resolved case
        # (OUT/run.toml, a checkpoint's) lists every key, these at their 2-D values, which
        # are therefore accepted.
        if given("tank", "breadth") and tk.breadth != TankSection.breadth:
            raise CaseError(f"tank.breadth = {tk.breadth:g} m: tank.shape = {tk.shape!r} is "
                            f"2-D (x-z plane) and has no breadth (use 'box' or 'cylinder' "
                            f"for a 3-D tank)")
        if given("tank", "y_front") and not (math.isnan(tk.y_front)
                                             or tk.y_front == -0.5 * tk.breadth):
            raise CaseError(f"tank.y_front = {tk.y_front:g} m: tank.shape = {tk.shape!r} is "
                            f"2-D (x-z plane) and has no front wall (use 'box' or "
                            f"'cylinder' for a 3-D tank)")
        for key in MOTION_3D_ONLY:
            sec = getattr(m, key)
            if getattr(sec, "file", "") or getattr(sec, "amplitude", 0.0):
                raise CaseError(f"motion.{key}: a 3-D motion, but tank.shape = {tk.shape!r} "
                                f"is 2-D (use 'box' or 'cylinder')")
        for name in ("probes", "gauges"):
            for i, item in enumerate(getattr(case, name)):
                if not (math.isnan(item.y) or item.y == 0.0):
                    raise CaseError(f"{name}[{i}].y: a 2-D case lies in the plane y = 0 "
                                    f"(tank.shape = {tk.shape!r}), got y = {item.y:g}")
    if math.isnan(tk.y_front):
        tk = dataclasses.replace(tk, y_front=-0.5 * tk.breadth)
    middle = 0.0 if dim == 2 else tk.y_front + 0.5 * tk.breadth
    case = dataclasses.replace(case, **{
        name: tuple(dataclasses.replace(item, y=middle) if math.isnan(item.y) else item
                    for item in getattr(case, name)) for name in ("probes", "gauges")})
    if dim == 2 and case.obstacles:
        raise CaseError("obstacles: obstacles need a 3-D tank (tank.shape 'box' or "
                        "'cylinder')")
    for i, ob in enumerate(case.obstacles):
        if not all(h > l for l, h in zip(ob.lo, ob.hi)):
            raise CaseError(f"obstacles[{i}] ({ob.name}): hi must exceed lo in x, y and z, "
                            f"got lo = {list(ob.lo)}, hi = {list(ob.hi)}")
    if case.fluid.initial_velocity == "box_mode" and tk.shape != "box":
        raise CaseError("fluid.initial_velocity: 'box_mode' needs tank.shape = 'box'")
    if ph.no_slip and ph.nu == 0.0:
        raise CaseError("physics.no_slip: no-slip walls act through the laminar viscous "
                        "term; set physics.nu > 0 (water: 1e-6 m^2/s)")
    return dataclasses.replace(case, physics=ph, motion=m, tank=tk)


def _check_inside_tank(case: Case) -> None:
    """Probes and gauges must lie in the tank (walls included): one outside would record
    NaN for the whole run."""
    tk = case.tank
    tol = 1e-9 * max(tk.length, tk.height, tk.radius)
    ext = lattice_extent(case)
    box = tk.shape in ("rectangular", "box")
    three = case_dim(case) == 3
    y_lo, y_hi = (tk.y_front, tk.y_front + ext[1 if box else 0]) if three else (0.0, 0.0)
    y_text = f"y in [{y_lo:g}, {y_hi:g}] m, " if three else ""
    if box:
        x_lo, x_hi = tk.x_left, tk.x_left + ext[0]
    else:
        x_lo, x_hi = tk.centre[0] - tk.radius, tk.centre[0] + tk.radius
    for i, pr in enumerate(case.probes):
        y = pr.y if three else 0.0
        in_y = y_lo - tol <= y <= y_hi + tol
        if box:
            inside = (x_lo - tol <= pr.x <= x_hi + tol and -tol <= pr.z <= ext[-1] + tol
                      and in_y)
            where = f"the tank is x in [{x_lo:g}, {x_hi:g}] m, {y_text}z in [0, {ext[-1]:g}] m"
        else:
            inside = (math.hypot(pr.x - tk.centre[0], pr.z - tk.centre[1]) <= tk.radius + tol
                      and in_y)
            where = (f"the tank is the circle of radius {tk.radius:g} m about {tk.centre}"
                     + (f", {y_text[:-2]}" if three else ""))
        if not inside:
            point = f"({pr.x:g}, {pr.y:g}, {pr.z:g})" if three else f"({pr.x:g}, {pr.z:g})"
            raise CaseError(f"probes[{i}] ({pr.name}): {point} m is outside "
                            f"the tank ({where})")
    for i, ob in enumerate(case.obstacles):
        if box:
            lo_t, hi_t = (x_lo, y_lo, 0.0), (x_hi, y_hi, ext[-1])
        else:   # the cylinder: the obstacle's (x, z) corners within the circle
            lo_t, hi_t = (x_lo, y_lo, tk.centre[1] - tk.radius), (x_hi, y_hi,
                                                                 tk.centre[1] + tk.radius)
        if not all(l - tol <= a and b <= h + tol for a, b, l, h in zip(ob.lo, ob.hi, lo_t,
                                                                       hi_t)):
            raise CaseError(f"obstacles[{i}] ({ob.name}): lo = {list(ob.lo)}, hi = "
                            f"{list(ob.hi)} m reaches outside the tank interior "
                            f"{[round(v, 9) for v in lo_t]} .. {[round(v, 9) for v in hi_t]} m")
    for i, g in enumerate(case.gauges):
        y = g.y if three else 0.0
        if not (x_lo - tol <= g.x <= x_hi + tol and y_lo - tol <= y <= y_hi + tol):
            at = f"(x, y) = ({g.x:g}, {g.y:g}) m" if three else f"x = {g.x:g} m"
            raise CaseError(f"gauges[{i}] ({g.name}): {at} is outside the tank "
                            f"(x in [{x_lo:g}, {x_hi:g}] m{', ' + y_text[:-2] if three else ''})")


def _strings(node, path=""):
    """(key path, value) of every string of a case_to_dict tree, e.g. ('probes[2].name', ..)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _strings(v, f"{path}.{k}" if path else k)
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _strings(v, f"{path}[{i}]")
    elif isinstance(node, str):
        yield path, node


def _check_text(case: Case) -> None:
    """The strings of a case end up in OUT/run.toml, the log and HDF5 attributes: each must
    be UTF-8 text (a --set value or a path from the command line may carry undecodable
    bytes, which Python keeps as surrogates and no UTF-8 file can hold); the case name one
    line of printable text (it opens the log's start line, which `parsph status --pieces`
    parses line by line); the probe and gauge names as NAME_RULE says (dataset names)."""
    for path, value in _strings(case_to_dict(case)):
        try:
            data = value.encode("utf-8", "surrogateescape")
        except UnicodeEncodeError as e:
            raise CaseError(f"{path}: not UTF-8 text (character {e.start})") from None
        why = not_utf8(data)
        if why:
            raise CaseError(f"{path}: {why}")
    if not case.case.name.isprintable():
        raise CaseError(f"case.name = {case.case.name!r}: must be one line of printable "
                        f"characters (it heads the log's start line)")
    seen = {}
    for section in ("probes", "gauges"):
        for i, item in enumerate(getattr(case, section)):
            key = f"{section}[{i}].name"
            if not (NAME_PATTERN.fullmatch(item.name) and len(item.name) <= NAME_MAX_LENGTH):
                raise CaseError(f"{key} = {item.name!r}: not a valid name; it becomes an HDF5 "
                                f"dataset name in the time series ({NAME_RULE})")
            if item.name in seen:
                raise CaseError(f"{key} = {item.name!r}: the name of {seen[item.name]} "
                                f"already; probe and gauge names must be unique")
            seen[item.name] = key


def _check_outside_obstacles(case: Case) -> None:
    """No probe inside an obstacle's body: there the pressure field is the wall particles'
    (or nothing, in a hollow obstacle), not the liquid's, and the probe reads 0 Pa. A probe
    on a face, where a sensor sits, is allowed: "inside" is deeper than half a spacing
    below every liquid face of the box as given (its first wall layer lies dp/2 inside the
    surface, and where a side is not a whole number of dp the lattice moves it by up to
    dp/2). A resting obstacle's bottom face is no liquid face (the floor)."""
    if not case.obstacles:
        return
    margin = 0.5 * case.particles.dp
    floor = tank_bottom(case)
    for i, pr in enumerate(case.probes):
        point = (pr.x, pr.y, pr.z)
        for j, ob in enumerate(case.obstacles):
            resting = abs(ob.lo[2] - floor) <= 1e-9 * case.particles.dp
            below = math.inf if resting else point[2] - ob.lo[2]
            depth = min(below, *(p - l for p, l in zip(point[:2], ob.lo[:2])),
                        *(h - p for p, h in zip(point, ob.hi)))
            if depth > margin:
                raise CaseError(f"probes[{i}] ({pr.name}): ({pr.x:g}, {pr.y:g}, {pr.z:g}) m "
                                f"is inside obstacles[{j}] ({ob.name}), {depth:.3g} m from its "
                                f"nearest liquid face (more than dp/2 = {margin:g} m): a probe "
                                f"in the solid reads 0 Pa; put it on a face or in the liquid")


class BareWord(str):
    """An override value that is not valid TOML (`--set scheme.divergence=vem`): taken as
    a string only by string keys."""


def parse_override(text: str):
    """`section.key=value` -> (['section', 'key'], value); value parsed as TOML, else str."""
    if "=" not in text:
        raise CaseError(f"--set {text}: expected section.key=value")
    key, value = text.split("=", 1)
    parts = key.strip().split(".")
    if len(parts) < 2 or not all(parts):
        raise CaseError(f"--set {text}: the key must be section.key")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = BareWord(value.strip())
    return parts, parsed


def apply_overrides(raw: dict, overrides) -> dict:
    raw = _deepcopy(raw)
    for text in overrides or ():
        parts, value = parse_override(text)
        node = raw
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise CaseError(f"--set {text}: {p} is not a section")
        node[parts[-1]] = value
    return raw


def _deepcopy(d):
    if isinstance(d, dict):
        return {k: _deepcopy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deepcopy(v) for v in d]
    return d


def not_utf8(data: bytes) -> str:
    """'' if `data` is UTF-8 text, else why not, naming the first bad byte."""
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as e:
        return f"not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})"
    return ""


def read_utf8(path) -> str:
    """The text of a file the user gives (case file, motion table); CaseError naming the
    file if it cannot be read or is not UTF-8 (TOML is UTF-8 by definition)."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise CaseError(f"{path}: cannot read it ({e.strerror})") from None
    why = not_utf8(data)
    if why:
        raise CaseError(f"{path}: {why}")
    return data.decode("utf-8")


def read_case_raw(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CaseError(f"{path}: case file not found")
    try:
        return tomllib.loads(read_utf8(path))
    except tomllib.TOMLDecodeError as e:
        raise CaseError(f"{path}: not valid TOML ({e})") from None


def load_case(path, overrides=()) -> Case:
    raw = apply_overrides(read_case_raw(path), overrides)
    return case_from_dict(raw, source_dir=str(Path(path).resolve().parent))


def case_to_dict(case: Case) -> dict:
    out = {}
    for f in dataclasses.fields(Case):
        if f.name == "source_dir":
            continue
        v = getattr(case, f.name)
        if f.name in LIST_SECTIONS:
            out[f.name] = [dataclasses.asdict(x) for x in v]
        else:
            out[f.name] = dataclasses.asdict(v)
    return _listify(out)


def _listify(d):
    if isinstance(d, dict):
        return {k: _listify(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_listify(v) for v in d]
    return d
