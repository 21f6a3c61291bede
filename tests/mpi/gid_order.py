"""Driver for tests/test_collective_output.py (run under mpiexec): Domain.in_gid_order on
synthetic rows, every rank checking its slab against the one-process answer.

    python -m mpi4py tests/mpi/gid_order.py

Cases: gids with gaps (particles lost: scattered ones, a long run, the first and the last)
spread at random over the ranks but rank 1, which owns no rows; the same with halo rows
(copies of other ranks' particles, wrong values) between the owned ones, which `owned`
leaves out; all rows on the last rank; fewer rows than ranks over a huge gid range; no
rows at all. An assertion that fails
ends the job (python -m mpi4py aborts every rank); a rank that passes prints one line.
"""
import numpy as np

from parsph.parallel import SerialDomain, make_domain
from parsph.parallel.mpi import GID_BLOCKS_PER_RANK

dom = make_domain()
P, rank = dom.size, dom.rank


def fields_of(gid):
    """Rows whose every value is a function of the particle's gid."""
    gid = np.asarray(gid, dtype=np.int64)
    return {"vec": np.column_stack([gid * 0.5, -gid * 1.0, gid + 0.25]),
            "gid": gid,
            "kind": (gid % 3).astype(np.int8),
            "flag": gid % 7 == 0,
            "w": np.column_stack([gid % 11, gid % 13]).astype(np.float32)}


def check(name, present, owner, halo=False):
    """present: every gid of the case (unique, any order); owner: the rank of each;
    halo: interleave copies of some other ranks' rows (values off by one), not owned."""
    mine = fields_of(present[owner == rank])
    given, owned = mine, None
    if halo:
        copies = fields_of(present[owner != rank][::3])
        for field in copies:
            if field != "gid":
                copies[field] = copies[field] + np.ones((), copies[field].dtype)
        owned = np.zeros(len(mine["gid"]) + len(copies["gid"]), dtype=bool)
        owned[np.random.default_rng(rank).permutation(len(owned))[:len(mine["gid"])]] = True
        given = {f: np.empty((len(owned),) + a.shape[1:], a.dtype) for f, a in mine.items()}
        for field in given:
            given[field][owned] = mine[field]
            given[field][~owned] = copies[field]
    rows, first, n = dom.in_gid_order(given, owned)
    expect = np.sort(present)
    assert n == len(present), (name, n, len(present))
    k = len(rows["gid"])
    assert list(rows) == list(mine), (name, list(rows))
    for field, a in rows.items():
        assert a.dtype == mine[field].dtype and a.shape[1:] == mine[field].shape[1:], field
        assert len(a) == k, (name, field)
    assert np.array_equal(rows["gid"], expect[first:first + k]), (name, rank, first, k)
    whole = fields_of(expect)
    for field, a in rows.items():
        assert np.array_equal(a, whole[field][first:first + k]), (name, field)
    # the one-process answer of the same rows, in any input order, is the whole
    serial, s_first, s_n = SerialDomain(None).in_gid_order(fields_of(present))
    assert (s_first, s_n) == (0, len(present))
    half = SerialDomain(None).in_gid_order(fields_of(present), slice(0, len(present) // 2))
    assert np.array_equal(half[0]["gid"], np.sort(present[:len(present) // 2]))
    for field, a in serial.items():
        assert np.array_equal(a, whole[field]), (name, field)
    # the slabs follow each other in rank order and hold about a share each
    slabs = dom.allgather((first, k))
    assert [f for f, _ in slabs] == list(np.cumsum([0] + [c for _, c in slabs])[:-1]), slabs
    assert sum(c for _, c in slabs) == n
    if n:
        span = int(present.max() - present.min() + 1)
        block = -(-span // min(span, GID_BLOCKS_PER_RANK * P))
        assert k <= n // P + 1 + block, (name, k, n, P, block)
    return k


rng = np.random.default_rng(40)        # the same cases on every rank
n0 = 5000
alive = rng.random(n0) > 0.2
alive[1000:1700] = False               # a long run of lost particles
alive[:13] = alive[-4:] = False        # the first and the last ones lost
gaps = rng.permutation(np.flatnonzero(alive))
owner = rng.integers(0, P, len(gaps))
owner[owner == 1] = 0                  # rank 1 owns no rows
k_gaps = check("gaps", gaps, owner)
if rank == 1:
    assert k_gaps > 0                  # ... but writes its share
check("halo rows between the owned ones", gaps, owner, halo=True)
check("all on the last rank", gaps, np.full(len(gaps), P - 1))
few = np.array([9_000_000_000, 5])
check("fewer rows than ranks", few, np.array([0, P - 1]))
check("no rows", np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
print(f"rank {rank}/{P}: in_gid_order ok", flush=True)
