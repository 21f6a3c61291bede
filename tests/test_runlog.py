"""The pieces of a run read back from its log (parsph/runlog.py): where each piece started
and ended, how, on how many ranks, and which steps a killed piece lost and the next piece
computed again. The lines below are in the format `Run` writes (tests/test_restart.py
reads a real run's log the same way)."""
from parsph.runlog import NO_END, parse_pieces, pieces_table, recomputed_steps, summary

OPEN = ("parsph 0.1.0: spheric10 (δR-SPH, VEM+), {how}: 5175 fluid + 1830 wall particles "
        "on {ranks} rank(s), h = 0.008 m, c0 = 19.1 m/s, dt = 9.4e-05 s, rhoref = 1003.1; "
        "set-up 0.5 s")
LOG = [
    OPEN.format(how="start", ranks=2),
    "software: python 3.11.7, numpy 2.4.6",
    "t = 0.0500 / 8.35 s  step 600  dt 8.3e-05 s  30.0 steps/s  2e+05 particle-steps/s  "
    "work imbalance 1.01 (0 re-cuts)  ETA 1:00:00",
    "checkpoint o/checkpoints/ckpt_000001000.h5 at t = 0.083000 s, step 1000 (0.02 s)",
    "stopped on SIGUSR1 at t = 0.083000 s, step 1000: 1000 steps in 40.0 s (25.0 steps/s, "
    "1.7e+05 particle-steps/s); checkpoint o/checkpoints/ckpt_000001000.h5; continue with: "
    "parsph restart o",
    # piece 2: killed after its checkpoint at step 3000, last seen at step 3400
    OPEN.format(how="restart from o/checkpoints/ckpt_000001000.h5 at t = 0.083000 s, "
                "step 1000", ranks=1),
    "checkpoint o/checkpoints/ckpt_000003000.h5 at t = 0.250000 s, step 3000 (0.02 s)",
    "t = 0.2830 / 8.35 s  step 3400  dt 8.3e-05 s  30.0 steps/s  2e+05 particle-steps/s  "
    "work imbalance 1.00 (0 re-cuts)  ETA 1:00:00",
    # piece 3 restarts from the killed piece's newest checkpoint, on other software
    OPEN.format(how="restart from o/checkpoints/ckpt_000003000.h5 at t = 0.250000 s, "
                "step 3000", ranks=4),
    "warning: this restart computes with other software than the checkpoint was written "
    "with (numba 0.60.0 -> 0.68.1): the continuation is a valid run, but its bits may "
    "differ from an uninterrupted run's",
    "FAILED at t = 0.300000 s, step 3600: a particle left the tank",
    # piece 4 from the same checkpoint to the end
    OPEN.format(how="restart from o/checkpoints/ckpt_000003000.h5 at t = 0.250000 s, "
                "step 3000", ranks=2),
    "done: t = 8.350023 s, 97000 steps in 3880.0 s (25.0 steps/s, 1.7e+05 "
    "particle-steps/s), 0 particles lost, 0 steps at dt_min, 10 migrations, 2 re-cuts; "
    "final state o/final.h5",
]


def test_each_piece_has_its_start_end_ranks_and_ending():
    p = parse_pieces(LOG)
    assert [x.source for x in p] == ["start", "ckpt_000001000.h5", "ckpt_000003000.h5",
                                     "ckpt_000003000.h5"]
    assert [x.ranks for x in p] == [2, 1, 4, 2]
    assert [(x.step_start, x.step_end) for x in p] == [(0, 1000), (1000, 3400),
                                                       (3000, 3600), (3000, 100000)]
    assert [x.t_end for x in p] == [0.083, 0.283, 0.3, 8.350023]
    assert [x.wall for x in p] == [40.0, None, None, 3880.0]
    assert p[0].ended == "stopped on SIGUSR1" and p[1].ended == NO_END
    assert p[2].ended == "failed: a particle left the tank" and p[3].ended == "done"
    assert p[1].last_checkpoint == "ckpt_000003000.h5"
    assert p[2].remarks and "other software" in p[2].remarks[0] and not p[3].remarks


def test_a_restart_behind_the_previous_piece_computes_its_steps_again():
    p = parse_pieces(LOG)
    # piece 2 got to step 3400 and piece 3 restarted at 3000; the failed piece 3 reached
    # step 3600, which piece 4 computes again from 3000
    assert recomputed_steps(p) == [0, 0, 400, 600]
    line = summary(p)
    assert "4 piece(s) from t = 0.000000 to 8.350023 s: 100000 steps" in line
    assert "101000 computed (1000 again, by restarts from behind where the piece before got)" \
        in line
    assert "3920.0 s of wall time in the 2 piece(s) that say (2 without: killed, failed or still running)" \
        in line
    assert line.endswith("on 1, 2, 4 rank(s)")
    table = pieces_table(p)
    assert "| 2 | ckpt_000001000.h5 | 1 | 0.083000 | 1000 | ≥ 0.283000 | ≥ 3400 | ≥ 2400 |" \
        in table
    assert "400 steps of piece 2 again" in table and "| 25.0 | done; 600 steps of piece 3 again |" in table


def test_a_log_of_another_program_has_no_pieces():
    assert parse_pieces(["hello", "t = 1 / 2 s  step 3"]) == []
    assert summary([]).startswith("no pieces") and pieces_table([]) == summary([]) + "\n"
