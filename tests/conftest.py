"""Suite-wide pytest settings.

`make test` runs the suite on two pytest-xdist workers, one test file each at a time, in
the order collected: the files that take longest start first, so that the last minutes
do not leave one worker with a long file and the other idle."""

LONGEST_FIRST = ("test_3d.py", "test_schemes.py", "test_mpi.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONGEST_FIRST)))
