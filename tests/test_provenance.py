"""The software record of a run (parsph/provenance.py): what it says and how two records
are compared (a restart on other software, a rank on another CPU)."""
import h5py
import numba
import numpy as np

from parsph import provenance


def test_the_record_names_the_versions_in_use():
    stack = provenance.software_stack()
    assert stack["numpy"] == np.__version__ and stack["numba"] == numba.__version__
    assert stack["h5py"] == h5py.__version__ and stack["hdf5"] == h5py.version.hdf5_version
    assert stack["numba_cpu"] and stack["cpu"]
    line = provenance.describe(stack)
    assert f"numba {numba.__version__}" in line and f"for {stack['numba_cpu']} on" in line


def test_differences_name_what_changed():
    old = provenance.software_stack()
    new = dict(old, numba="9.9.9", cpu="another CPU")
    assert provenance.differences(old, old) == []
    assert provenance.differences(old, new) == [f"numba {old['numba']} -> 9.9.9",
                                               f"cpu {old['cpu']} -> another CPU"]
    assert provenance.differences(None, new) == []        # a checkpoint without a record
    assert provenance.rank_differences([old, old]) == []
    lines = provenance.rank_differences([old, old, dict(old, numba_cpu="haswell")])
    assert lines == [f"rank 2 computes with other software or another CPU than rank 0 "
                     f"(numba_cpu {old['numba_cpu']} -> haswell)"]
