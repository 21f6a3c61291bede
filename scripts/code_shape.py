"""The shape of parsph's code, as figures a redesign can be held to:

    python scripts/code_shape.py [CHECKOUT]          (default: this checkout)

Prints, for the package parsph/ of CHECKOUT:

    modules, lines              the package's .py files and their lines
    files per scheme            for each enhancement of parsph.schemes, the modules that
                                name a particle field it owns (`.field`, `"field`) or one
                                of its case keys (`.key`): what a newcomer reads and
                                edits to follow one through the code
    neighbour-list loops        loops `for k in range(nb_start[i], nb_start[i + 1])`
                                written by hand in a kernel
    host dim branches           comparisons of a dimension (`dim ==`, `.dim !=`, ...)
                                outside parsph/kernels/, by module
    tank.shape tests            comparisons of `tank.shape` (standing for the dimension)
    longest kernel signature    the numba-compiled function with the most parameters
    repeated code               the pairs of places `duplicates` finds in parsph/ (when
                                the command is installed)

It reads the files as text and the syntax tree (ast); it imports nothing of parsph but
the SCHEMES table, from CHECKOUT.
"""
from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

PAIR_LOOP = re.compile(r"for \w+ in range\(nb_start\[\w+\],\s*nb_start\[\w+ \+ 1\]\)")
DIM_TEST = re.compile(r"\bdim\b\s*[=!]=|[=!]=\s*[\w.]*\bdim\b|\bdim\b\s+(?:not\s+)?in\b")
SHAPE_TEST = re.compile(r"tank\.shape\s*[=!]=|tank\.shape\s+(?:not\s+)?in\b")


def modules(package):
    return sorted(p for p in package.rglob("*.py") if "__pycache__" not in p.parts)


def is_njit(decorator):
    """@numba.njit, @njit, @numba.njit(...), @numba.jit(nopython=True)."""
    target = decorator.func if isinstance(decorator, ast.Call) else decorator
    name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
    return name in ("njit", "jit", "vectorize", "guvectorize")


def kernel_signatures(path):
    """[(parameter count, 'module:function')] of the numba-compiled functions of `path`."""
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and any(map(is_njit, node.decorator_list)):
            n = len(node.args.posonlyargs) + len(node.args.args) + len(node.args.kwonlyargs)
            found.append((n, f"{path.stem}:{node.name}"))
    return found


def scheme_names(checkout):
    """{label: a regex of its fields (`.f`, `"f`) and case keys (`.key`)} from CHECKOUT's
    parsph.schemes.SCHEMES; a key `scheme.vem_plus_*` matches every `.vem_plus_...`."""
    sys.path.insert(0, str(checkout))
    from parsph.schemes import SCHEMES
    found = {}
    for s in SCHEMES:
        keys = [k.split("=")[0].strip().split(".")[-1] for k in s.keys]
        keys = [re.escape(k[:-1]) + r"\w*" if k.endswith("*") else re.escape(k) for k in keys]
        fields = r"(?:\.|[\"'])(?:" + "|".join(map(re.escape, s.fields)) + r")\b"
        found[s.label] = re.compile(fields + r"|\.(?:" + "|".join(keys) + r")\b")
    return found


def main():
    checkout = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent.parent)
    package = checkout.resolve() / "parsph"
    files = modules(package)
    texts = {p: p.read_text() for p in files}
    rel = {p: str(p.relative_to(package)) for p in files}
    print(f"# {package}")
    print(f"modules: {len(files)}")
    print(f"lines: {sum(t.count(chr(10)) for t in texts.values())}")

    for label, names in scheme_names(checkout.resolve()).items():
        hit = sorted(rel[p] for p, t in texts.items() if names.search(t))
        print(f"files naming the fields or keys of {label}: {len(hit)} ({', '.join(hit)})")

    loops = Counter({rel[p]: len(PAIR_LOOP.findall(t)) for p, t in texts.items()})
    loops = +loops
    print(f"neighbour-list loops written by hand: {sum(loops.values())} "
          f"({', '.join(f'{m} {n}' for m, n in loops.most_common())})")

    host = [p for p in files if "kernels" not in p.relative_to(package).parts]
    dims = +Counter({rel[p]: len(DIM_TEST.findall(texts[p])) for p in host})
    print(f"host-code dim branches: {sum(dims.values())} "
          f"({', '.join(f'{m} {n}' for m, n in dims.most_common())})")
    shapes = +Counter({rel[p]: len(SHAPE_TEST.findall(texts[p])) for p in files})
    print(f"tank.shape tests: {sum(shapes.values())} "
          f"({', '.join(f'{m} {n}' for m, n in shapes.most_common())})")

    sigs = sorted((s for p in files for s in kernel_signatures(p)), reverse=True)
    print(f"numba-compiled functions: {len(sigs)}")
    print(f"longest kernel signature: {sigs[0][0]} parameters ({sigs[0][1]}); "
          f"next {', '.join(f'{n} ({name})' for n, name in sigs[1:4])}")

    if shutil.which("duplicates"):
        done = subprocess.run(["duplicates", "--seconds", "120"], cwd=package,
                              capture_output=True, text=True)
        print(f"repeated code: {done.stdout.splitlines()[0] if done.stdout else '?'}")
    else:
        print("repeated code: (the duplicates command is not installed)")


if __name__ == "__main__":
    main()
