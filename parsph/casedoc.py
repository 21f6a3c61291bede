"""A case as TOML (the resolved case a run writes to OUT/run.toml) and the case-file
reference docs/case-file.md, made from the schema and the derived constants:

    python -m parsph.casedoc > docs/case-file.md
"""
from __future__ import annotations

import dataclasses
import math
import re

from .derivation import Derived
from .schema import LIST_SECTIONS, Case

# ---------------------------------------------------------------------------------------
# TOML writer (the resolved case, OUT/run.toml) and the key reference (docs/case-file.md)
# ---------------------------------------------------------------------------------------

def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        if isinstance(v, float) and math.isnan(v):
            return "nan"
        return repr(v)
    if isinstance(v, str):
        # a TOML basic string holds no raw control character (a multi-line description)
        return '"' + "".join(
            "\\" + c if c in '"\\' else f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7f
            else c for c in v) + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def to_toml(d: dict, prefix="") -> str:
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                body = to_toml(item)
                tables.append(("[" + k + "]", None, body))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for t in tables:
        if len(t) == 3:
            out += f"\n[[{prefix}{t[0][1:-1]}]]\n" + t[2]
        else:
            k, v = t
            out += f"\n[{prefix}{k}]\n" + to_toml(v, prefix=f"{prefix}{k}.")
    return out


def case_reference_markdown() -> str:
    out = ["# Case-file reference", "",
           "Generated from `parsph/schema.py` by `python -m parsph.casedoc > docs/case-file.md`;",
           "a test checks that this file is up to date. Case files are TOML. Every key is",
           "optional; a key not listed here is an error. Any key can be overridden on the",
           "command line with `--set section.key=value` (value in TOML syntax).", ""]

    def section(cls, title):
        out.extend([f"## `[{title}]`", ""])
        doc = {"case": "Identification.", "time": "Time integration and stop conditions.",
               "output": "What is written, how often.",
               "checkpoint": "Restart files OUT/checkpoints/ckpt_<step>.h5 (parallel HDF5). "
                             "A run also checkpoints and exits 0 on SIGTERM or SIGUSR1 and "
                             "when `time.wall_budget` is used up. On `parsph restart` only "
                             "the keys of `[output]`, `[checkpoint]`, `[parallel]`, "
                             "`time.t_end`, `time.max_steps`, `time.wall_budget` and "
                             "`case.description` may change.",
               "physics": "Liquid properties, gravity, EOS.",
               "particles": "Resolution.", "scheme": "The numerical scheme (δR-SPH).",
               "tank": "Tank geometry, in the tank frame (x right, z up, bottom at z = 0).",
               "fluid": "Initial liquid.",
               "motion": "Prescribed rigid tank motion: x = R(t)(X − pivot) + pivot + s(t), "
                         "R = R_z R_y R_x (the rotation about x applied first); the angle "
                         "about y is the roll (table + harmonic; positive raises the +x "
                         "end, as in 2-D), s = (sway, translation_y, heave). 2-D cases "
                         "take the roll, sway and heave only.",
               "motion.roll_table": "Roll angle from a table (linear interpolation).",
               "motion.roll": "Harmonic roll (amplitude in degrees).",
               "motion.sway": "Harmonic horizontal displacement (amplitude in m).",
               "motion.heave": "Harmonic vertical displacement (amplitude in m).",
               "limits": "Particle removal and the lost-particle stop.",
               "parallel": "How the particles are shared between MPI ranks (no effect on "
                           "the results).",
               "probes": "Array of tables `[[probes]]`: pressure probes fixed to the tank.",
               "gauges": "Array of tables `[[gauges]]`: free-surface gauges fixed to the tank.",
               "obstacles": "Array of tables `[[obstacles]]` (3-D): rectangular obstacles "
                            "of wall particles, fixed to the tank; one standing on the "
                            "bottom (lo z = 0 in a box) has no wall particles under it.",
               "motion.rotation_x_table": "3-D: angle about x from a table (right-handed).",
               "motion.rotation_x": "3-D: harmonic rotation about x (amplitude in degrees, "
                                    "right-handed).",
               "motion.rotation_z_table": "3-D: angle about z from a table (right-handed).",
               "motion.rotation_z": "3-D: harmonic rotation about z (amplitude in degrees, "
                                    "right-handed).",
               "motion.translation_y": "3-D: harmonic displacement along y (amplitude in m)."}
        if title in doc:
            out.extend([doc[title], ""])
        out.append("| key | default | unit | meaning |")
        out.append("|---|---|---|---|")
        subs = []
        for f in dataclasses.fields(cls):
            if f.default_factory is not dataclasses.MISSING:
                subs.append((f.default_factory, f"{title}.{f.name}"))
                continue
            md = f.metadata
            meaning = md.get("doc", "")
            if md.get("choices"):
                meaning += " One of " + ", ".join(f"`{c}`" for c in md["choices"]) + "."
            default = f.default
            dtext = "−length/2" if isinstance(default, float) and math.isnan(default) else \
                _toml_value(default)
            out.append(f"| `{f.name}` | `{dtext}` | {md.get('unit', '')} | {meaning} |")
        out.append("")
        for cls2, t2 in subs:
            section(cls2, t2)

    for f in dataclasses.fields(Case):
        if f.name == "source_dir":
            continue
        cls = LIST_SECTIONS.get(f.name) or f.default_factory
        section(cls, f.name)
    out += ["## Derived constants", "",
            "Derived by `parsph.derivation.derive` (printed by `parsph info`, written to the",
            "`[derived]` table of `OUT/run.toml`):", ""]
    for name, comment in _derived_comments().items():
        out.append(f"- `{name}`: {comment}")
    out.append("")
    return "\n".join(out)


def _derived_comments() -> dict:
    import inspect
    src = inspect.getsource(Derived)
    return {m.group(1): m.group(2).strip() for m in
            re.finditer(r"^\s+(\w+): \w+\s+# (.*)$", src, re.M)}


if __name__ == "__main__":
    print(case_reference_markdown(), end="")
