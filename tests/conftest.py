"""Suite-wide pytest settings.

`make test` runs the suite on two pytest-xdist workers, one test file each at a time, in
the order collected: the files that take longest start first, so that the last minutes
do not leave one worker with a long file and the other idle."""

# measured in CI (two workers, seconds per file, a busy machine): 3-D ~700, the 2-D dam
# break under mpiexec ~500, the full-disk runs ~500, schemes ~390, physics ~310, scheme
# kernels ~230, restart ~230, 3-D under mpiexec ~210, the rest under 70 each
LONGEST_FIRST = ("test_3d.py", "test_mpi_dambreak.py", "test_reliability.py",
                 "test_schemes.py", "test_physics.py", "test_scheme_kernels.py",
                 "test_restart.py", "test_3d_mpi.py", "test_vem_plus_solve.py", "test_mpi.py",
                 "test_viscous_walls.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONGEST_FIRST)))
