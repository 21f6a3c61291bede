"""Suite-wide pytest settings.

`make test` runs the suite on two pytest-xdist workers, one test file each at a time, in
the order collected: the files that take longest start first, so that the last minutes
do not leave one worker with a long file and the other idle."""

# measured in CI (two workers, seconds per file): the 2-D dam break under mpiexec ~500,
# 3-D ~550, the full-disk runs ~330, schemes ~280, the 10^4-step run ~280, physics ~250,
# 3-D under mpiexec ~220, restart ~200, scheme kernels ~120, the rest under 110 each
LONGEST_FIRST = ("test_3d.py", "test_mpi_dambreak.py", "test_reliability.py",
                 "test_schemes.py", "test_long_run.py", "test_physics.py", "test_3d_mpi.py",
                 "test_restart.py", "test_scheme_kernels.py", "test_mpi.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONGEST_FIRST)))
