"""The batch engine's scheduling (schedule.py, fast.py, batch.py): same numbers as the complete
step, one batch shape, no recompilation, lanes independent of their neighbours."""

import helpers
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import suitcase_jax as sj
from suitcase_jax import batch
from suitcase_jax.integrate.fast import fast_step
from suitcase_jax.integrate.lanes import Lane, pack, unpack_const, unpack_lane
from suitcase_jax.integrate.stepper import lane_cache, step
from suitcase_jax.outcomes import RUNNING, STATE_B, STATE_N

FIG9 = dict(helpers.FIG9, zeta=0.5)


def _rows(n=16, t_end=2.0, batch_size=16):
    v = np.linspace(0.5, 3.0, n)
    b0 = np.linspace(-0.4, -0.1, n)
    return batch.prepare_rows(sj.Params(v=v, t_end=t_end, **FIG9), "L", b0, 0.0, 0.0, batch_size)


def _advance(consts, rows, n_steps):
    """Rows after n_steps complete steps (the reference route: stepper.step, vmapped)."""

    def one(crow, row):
        p, der = unpack_const(crow)
        c = unpack_lane(row).c
        for _ in range(n_steps):
            c = step(p, der, c)
        return pack(Lane(c, *lane_cache(p, der, c)))

    return np.asarray(jax.jit(jax.vmap(one))(jnp.asarray(consts), jnp.asarray(rows)))


@pytest.fixture(scope="module")
def both_routes():
    """8 Fig. 9 trajectories (rocking, with flight phases) by the complete step, and at every
    step the fast step of the lane's class from the same point (one compilation for both)."""
    consts, rows = _rows(n=8, t_end=1.5, batch_size=8)

    def run(crow, row):
        p, der = unpack_const(crow)

        def body(lane, _):
            fast, slow = fast_step(p, der, lane, False)
            fast_n, slow_n = fast_step(p, der, lane, True)
            flying = lane.c.d.mode == STATE_N
            slow = jnp.where(flying, slow_n, slow)
            fast = pack(jax.tree_util.tree_map(lambda a, b: jnp.where(flying, b, a), fast, fast_n))
            c = step(p, der, lane.c)
            new = Lane(c, *lane_cache(p, der, c))
            c0 = lane.c
            d0, d1, n0, n1 = c0.d, c.d, c0.tally, c.tally
            changed = (
                (d0.mode != d1.mode)
                | jnp.any(d0.flags != d1.flags)
                | jnp.any(n0.impacts != n1.impacts)
                | (n0.liftoffs != n1.liftoffs)
                | (n0.captures != n1.captures)
                | (c0.outcome.status != c.outcome.status)
            )
            applies = (c0.outcome.status == RUNNING) & (d0.mode != STATE_B)
            return new, (applies, changed, slow, flying, fast, pack(new))

        return jax.lax.scan(body, unpack_lane(row), None, length=1500)[1]

    out = jax.jit(jax.vmap(run))(jnp.asarray(consts), jnp.asarray(rows))
    return [np.asarray(a) for a in out]


def test_fast_step_equals_complete_step_where_nothing_happens(both_routes):
    applies, changed, slow, flying, fast, full = both_routes
    ok = applies & ~slow
    # both classes are exercised: one-wheel and flight steps committed by the fast path
    assert (ok & ~flying).sum() > 1000 and (ok & flying).sum() > 100
    # where the fast step commits, it equals the complete step (two routes, same arithmetic)
    np.testing.assert_allclose(fast[ok], full[ok], rtol=1e-12, atol=1e-12)


def test_fast_step_hands_every_event_to_the_complete_step(both_routes):
    """Wherever a step changes the discrete state (contact flags, motion state, counters,
    outcome), the fast step refused to commit it."""
    applies, changed, slow, flying, fast, full = both_routes
    events = applies & changed
    assert events.sum() >= 8, "the trajectories must contain events"
    assert np.all(slow[events])


def test_lane_layout_equals_a_traced_start_and_its_cache():
    """lanes.lane_shapes declares the lane's fields without tracing a RHS: they must be those
    of a real start (initial_carry) and its cache (lane_cache), leaf by leaf."""
    from suitcase_jax.integrate.initial import initial_carry
    from suitcase_jax.integrate.lanes import lane_shapes
    from suitcase_jax.model.derived import derive

    def start(mode):
        p = sj.Params()
        der = derive(p)
        c = initial_carry(p, der, mode, -0.2, 0.1, 0.3)
        return Lane(c, *lane_cache(p, der, c))

    for mode in (0, 1, 2):
        traced = jax.eval_shape(lambda mode=mode: start(mode))
        assert jax.tree_util.tree_structure(traced) == jax.tree_util.tree_structure(lane_shapes())
        for a, b in zip(
            jax.tree_util.tree_leaves(traced), jax.tree_util.tree_leaves(lane_shapes())
        ):
            assert (a.shape, a.dtype) == (b.shape, b.dtype)


def test_one_batch_shape_whatever_the_number_of_trajectories(monkeypatch):
    shapes = []
    real = batch.mesh_program

    def spy(*a, **k):
        fn, shardings = real(*a, **k)

        def wrapped(c, r, n):
            shapes.append(r.shape)
            return fn(c, r, n)

        return wrapped, shardings

    monkeypatch.setattr(batch.programs, "mesh_program", spy)
    for n in (3, 16, 21, 40):
        consts, rows = _rows(n=n, t_end=0.5)
        batch.run_rows(consts, rows, batch_size=16, chunk_steps=64, devices=1)
    # a batch never shrinks (the old engine went down to 4 lanes, below MIN_BATCH = 8)
    assert set(shapes) == {(16, rows.shape[1])}
    assert batch.batch_lanes(5) == 8 and batch.batch_lanes(1000) == 1000
    assert batch.batch_lanes(1001) % batch.MIN_BATCH == 0


def test_second_call_compiles_nothing():
    compiles = []

    def listen(name, secs, **kw):
        if name == "/jax/core/compile/backend_compile_duration":
            compiles.append(secs)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        args = dict(batch_size=16, chunk_steps=64)
        params = sj.Params(v=np.linspace(1, 2, 5), t_end=0.3, **FIG9)
        sj.run_batch(params, np.full(5, -0.2), 0.0, 0.0, **args)
        compiles.clear()
        sj.run_batch(
            params.replace(v=np.linspace(0.6, 2.5, 11)), np.full(11, -0.3), 0.1, 0.0, **args
        )
        assert compiles == []
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


def test_a_lane_does_not_depend_on_its_neighbours():
    n = 24
    v = np.linspace(0.5, 3.0, n)
    b0 = np.linspace(-0.45, -0.05, n)
    params = sj.Params(v=v, t_end=2.0, **FIG9)
    allr = sj.run_batch(params, b0, 0.0, 0.0, batch_size=16, chunk_steps=64)
    sub = [3, 17, 22]
    some = sj.run_batch(params.replace(v=v[sub]), b0[sub], 0.0, 0.0, batch_size=16, chunk_steps=64)
    for k in batch.RESULT_KEYS:
        np.testing.assert_array_equal(np.asarray(allr[k])[sub], some[k], err_msg=k)


def test_one_lane_program_equals_the_batch_bit_for_bit():
    """`simulate`'s one-lane program (schedule.lane_step: not vmapped, real branches) gives a
    lane the numbers the batch engine gives it, every field of the final row to the last bit,
    on starts that rock, fly, get captured and fall."""
    consts, rows = _rows(n=12, t_end=2.0, batch_size=8)
    final = batch.run_rows(consts, rows, batch_size=8, chunk_steps=64, devices=1)
    res = batch.results_from_rows(final)
    assert (res["liftoffs"] > 0).any() and (res["captures"] > 0).any()
    assert len(set(res["outcome"].tolist())) >= 2
    for i in range(len(rows)):
        one, recs = batch.LaneState(consts[i : i + 1], rows[i : i + 1]).record(500)
        np.testing.assert_array_equal(one.rows[0], final[i], err_msg=f"lane {i}")
        np.testing.assert_array_equal(recs.rows[-1], final[i], err_msg=f"lane {i}, last record")


def test_results_do_not_depend_on_the_number_of_devices():
    """Each device runs its own batch of lanes with the same compiled program (batch.run_rows):
    splitting the trajectories over two devices changes no number."""
    if len(jax.local_devices()) < 2:
        pytest.skip("one JAX device in this process")
    n = 40
    params = sj.Params(v=np.linspace(0.5, 3.0, n), t_end=1.0, **FIG9)
    b0 = np.linspace(-0.45, -0.05, n)
    args = dict(batch_size=16, chunk_steps=64)
    one = sj.run_batch(params, b0, 0.0, 0.0, devices=1, **args)
    stats = {}
    two = sj.run_batch(params, b0, 0.0, 0.0, devices=2, stats=stats, **args)
    for k in batch.RESULT_KEYS:
        np.testing.assert_array_equal(one[k], two[k], err_msg=k)
    assert stats["fast_used"] > 0


def test_one_program_for_all_devices_loaded_warm_runs_each_device_s_lanes(monkeypatch, tmp_path):
    """The chunk program spans the devices (one compilation, one load): exported, stored, and
    loaded by a fresh process without tracing, each device's lanes give the numbers of the
    one-device run, and stay on their device."""
    if len(jax.local_devices()) < 2:
        pytest.skip("one JAX device in this process")
    from suitcase_jax import programs
    from suitcase_jax.integrate.lanes import const_width, lane_width

    consts, rows = _rows(n=8, t_end=0.5, batch_size=8)
    ref = batch.run_rows(consts, rows, batch_size=8, chunk_steps=64, devices=1)
    monkeypatch.setattr(programs, "cache_dir", lambda: str(tmp_path))
    devs = tuple(jax.local_devices()[:2])
    key = (8, lane_width(), const_width(), 8, batch.SLOW_BLOCK, batch.INNER, devs)
    monkeypatch.setattr(batch.programs, "_PROGRAMS", {})  # a fresh process: nothing loaded
    monkeypatch.setattr(programs, "_MEMO", {})
    batch.mesh_program(*key)  # traced, exported and stored
    monkeypatch.setattr(batch.programs, "_PROGRAMS", {})
    monkeypatch.setattr(programs, "_MEMO", {})
    monkeypatch.setattr(programs, "export", None)  # a warm start traces nothing
    prog, (rows_at, _, rounds_at) = batch.mesh_program(*key)
    both = np.concatenate([rows, rows[::-1]])  # device 1 gets them reversed
    out, counts = prog(
        jax.device_put(np.concatenate([consts, consts[::-1]]), rows_at),
        jax.device_put(both, rows_at),
        jax.device_put(np.int32(10**4), rounds_at),
    )
    assert {s.device for s in out.addressable_shards} == set(devs)
    assert np.asarray(counts).shape == (2, 4)
    out = np.asarray(out)
    np.testing.assert_array_equal(out[:8], ref)
    np.testing.assert_array_equal(out[8:], ref[::-1])


@pytest.mark.parametrize("bad", [0, -1, 1.5, "x", True, 10**6])
def test_devices_refused_with_the_value(bad):
    with pytest.raises(sj.ParamError, match="devices"):
        batch.resolve_devices(bad)


def test_tiles_streamed_through_the_batches_give_each_tile_its_rows():
    """run_stream refills a batch from the next tile while a tile's stragglers finish: every
    tile still gets exactly its own trajectories' final rows, an empty tile included."""
    consts, rows = _rows(n=40, t_end=0.5)
    whole = batch.run_rows(consts, rows, batch_size=16, chunk_steps=64)
    starts = list(range(0, 40, 7))
    tiles = [(k, consts[a : a + 7], rows[a : a + 7]) for k, a in enumerate(starts)]
    tiles.insert(2, ("empty", consts[:0], rows[:0]))
    got = dict(batch.run_stream(iter(tiles), batch_size=16, chunk_steps=64))
    assert sorted(got, key=str) == sorted([k for k, _, _ in tiles], key=str)
    assert got["empty"].shape == (0, rows.shape[1])
    np.testing.assert_array_equal(np.concatenate([got[k] for k in range(len(starts))]), whole)


def test_closing_the_stream_stops_the_devices():
    import threading
    import time

    consts, rows = _rows(n=40, t_end=0.5)
    before = threading.active_count()
    tiles = [(k, consts[a : a + 4], rows[a : a + 4]) for k, a in enumerate(range(0, 40, 4))]
    gen = batch.run_stream(iter(tiles), batch_size=16, chunk_steps=64)
    next(gen)
    gen.close()  # what a Ctrl-C in the consumer does
    deadline = time.time() + 30
    while threading.active_count() > before and time.time() < deadline:
        time.sleep(0.1)
    assert threading.active_count() == before


def test_step_cap_gives_unresolved_not_undecided():
    """A lane stopped by the step cap before t_end is `unresolved` (its own label), with the
    time it had reached; a lane that reaches t_end stays `undecided`.  Lane 0 starts with its
    step counter 2 short of the cap (STEP_CAP * t_end / dt), as a lane that stalled would."""
    from suitcase_jax.integrate.outcome import STEP_CAP
    from suitcase_jax.outcomes import OUTCOMES

    P = sj.Params(**FIG9, t_end=0.05)
    consts, rows = batch.prepare_rows(P, "L", np.array([-0.2, -0.1]), 0.0, psi0=0.0, batch_size=8)
    col = batch.lane_columns()
    cap = STEP_CAP * float(P.t_end) / float(P.dt)
    rows[0, col["n_steps"]] = cap - 2
    res = batch.results_from_rows(batch.run_rows(consts, rows, batch_size=8, chunk_steps=256))
    assert OUTCOMES[res["outcome"][0]] == "unresolved"
    assert 2 * float(P.dt) - 1e-12 <= res["t_outcome"][0] <= 3 * float(P.dt) + 1e-12
    assert OUTCOMES[res["outcome"][1]] == "undecided" and np.isnan(res["t_outcome"][1])
