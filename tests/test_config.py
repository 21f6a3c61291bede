"""Case files: derived constants, overrides, the resolved case and the key reference."""
import math
import tomllib
from pathlib import Path

import pytest

from parsph.casedoc import case_reference_markdown
from parsph.config import case_from_dict, read_case_raw, load_case
from parsph.derivation import derive
from parsph.schema import CaseError
from parsph.simulation import resolved_case_toml

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "runs"


def test_derived_constants_of_spheric10():
    d = derive(load_case(RUNS / "spheric10.toml"))
    # docs/theory.md §1-2 with H_fill = 0.093 m: h = 2 dp, c0 = 20 sqrt(g H), B = c0^2 rho0 / 7
    assert d.h == pytest.approx(0.008, rel=1e-15)
    c0 = 20.0 * math.sqrt(9.81 * 0.093)
    assert d.c0 == pytest.approx(c0, rel=1e-15)
    assert d.B == pytest.approx(c0 ** 2 * 1000.0 / 7.0, rel=1e-15)
    assert d.mass == pytest.approx(1000.0 * 0.004 ** 2, rel=1e-15)
    assert d.eta2 == pytest.approx((0.1 * 0.008) ** 2, rel=1e-15)
    assert d.ddt_coef == pytest.approx(0.1 * 0.016 * c0, rel=1e-15)
    assert d.hpdc_rate == pytest.approx(math.pi * c0 / 0.016, rel=1e-15)
    assert d.dt_min == pytest.approx(0.05 * 0.008 / c0, rel=1e-15)
    assert d.wall_acceleration  # a moving tank: Adami's wall-acceleration term on by default


def test_overrides_change_only_the_named_key():
    base = load_case(RUNS / "spheric10.toml")
    case = load_case(RUNS / "spheric10.toml", ["particles.dp=0.002", "scheme.delta=0.05",
                                               "scheme.wall_acceleration=\"off\""])
    assert case.particles.dp == 0.002 and case.scheme.delta == 0.05
    assert not derive(case).wall_acceleration
    assert case.tank == base.tank and case.motion == base.motion


def test_resolved_case_round_trips():
    case = load_case(RUNS / "spheric10.toml")
    text = resolved_case_toml(case)
    raw = tomllib.loads(text)
    assert raw["derived"]["c0"] == derive(case).c0
    again = case_from_dict(raw, source_dir=case.source_dir)
    assert again == case


@pytest.mark.parametrize("override, key", [
    ("tank.lenght=1.0", "tank.lenght"),
    ("particles.dp=\"abc\"", "particles.dp"),
    ("particles.dp=-0.01", "particles.dp"),
    ("tank.wall_layers=2", "tank.wall_layers"),
    ("physics.gravity=[0.0, 0.0, -9.81]", "physics.gravity"),       # 3 numbers in 2-D
    ("motion.rotation_x.amplitude=1.0", "motion.rotation_x"),         # a 3-D motion in 2-D
    ("scheme.wall_acceleration=\"sometimes\"", "scheme.wall_acceleration"),
    ("fluid.depth=0.6", "fluid.depth"),
    ("nonsense.key=1", "nonsense"),
])
def test_bad_keys_are_named(override, key):
    with pytest.raises(CaseError) as err:
        load_case(RUNS / "spheric10.toml", [override])
    assert str(err.value).startswith(key) or key in str(err.value)
    assert "\n" not in str(err.value)


def test_a_2d_probe_off_the_plane_is_named():
    raw = read_case_raw(RUNS / "spheric10.toml")
    raw["probes"] = [{"name": "p", "x": 0.0, "y": 0.01, "z": 0.1}]
    with pytest.raises(CaseError, match=r"^probes\[0\]\.y: a 2-D case lies in the plane"):
        case_from_dict(raw, str(RUNS))


def test_tank_dimensions_are_rounded_to_the_lattice_and_reported():
    # any dp runs: a dimension that is not a whole number of dp is rounded to the nearest
    # whole number of spacings (the walls then meet without a hole) and reported
    from parsph.derivation import lattice_rounding
    case = load_case(RUNS / "spheric10.toml", ["tank.length=0.901"])   # dp = 4 mm
    assert derive(case).tank_extent == (0.9, 0.508)
    assert lattice_rounding(case) == [("tank.length", 0.901, 0.9)]
    case = load_case(RUNS / "spheric10.toml", ["particles.dp=0.006"])
    length, height = derive(case).tank_extent
    assert length == pytest.approx(150 * 0.006) and height == pytest.approx(85 * 0.006)
    assert [k for k, _, _ in lattice_rounding(case)] == ["tank.height"]   # 0.508 -> 0.51
    assert lattice_rounding(load_case(RUNS / "spheric10.toml")) == []


def test_every_case_file_loads():
    for path in sorted(RUNS.glob("*.toml")):
        case = load_case(path)
        assert derive(case).c0 > 0, path


def test_case_file_reference_is_up_to_date():
    doc = (ROOT / "docs" / "case-file.md").read_text()
    assert doc == case_reference_markdown(), \
        "docs/case-file.md is stale: run `python -m parsph.casedoc > docs/case-file.md`"
