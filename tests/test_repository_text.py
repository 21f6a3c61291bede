"""The repository's prose speaks of the code and its users: no docstring, comment or page
refers the reader to an issue by number or to the working sessions the code was written
in, which a reader of the repository has no record of (docs/design.md, "Conventions")."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TREES = ("parsph", "tests", "benchmarks", "analysis", "runs", "slurm", "scripts", "docs")
SUFFIXES = {".py", ".md", ".sh", ".sbatch", ".toml", ".txt", ""}
# an issue by number ("issue 40", "issues 3 and 13", "#40" after "issue"), or a session
# of work ("this session", "an earlier session", "the working session")
PRIVATE = re.compile(r"\bissues? #?\d+|\b(?:this|that|next|earlier|previous|working|a|one)"
                     r" sessions?\b", re.IGNORECASE)


def texts():
    yield ROOT / "README.md"
    for tree in TREES:
        for path in sorted((ROOT / tree).rglob("*")):
            if (path.is_file() and path.suffix in SUFFIXES and "__pycache__" not in path.parts
                    and path != Path(__file__).resolve() and "data" not in path.parts):
                yield path


def test_no_prose_refers_to_issue_numbers_or_sessions():
    found = []
    for path in texts():
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except UnicodeDecodeError:
            continue
        found += [f"{path.relative_to(ROOT)}:{n}: {m.group(0)}" for n, line in
                  enumerate(lines, 1) for m in [PRIVATE.search(line)] if m]
    assert not found, "private references:\n" + "\n".join(found)


def test_the_pattern_finds_what_it_forbids():
    for text in ("see issue 40", "Issues 3 and 13", "issue #12", "in an earlier session",
                 "when the working session ended"):
        assert PRIVATE.search(text), text
    for text in ("an issue of the grid", "no session here", "12 issues"):
        assert not PRIVATE.search(text), text
