"""suitcase_jax/schema.py is the one declaration of the results, derived fields and initial
conditions: the docs table, the engine's result keys and the file's attributes follow it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from suitcase_jax import schema
from suitcase_jax.model.params import FIELDS

ROOT = Path(__file__).resolve().parent.parent


def test_docs_table_matches_the_schema():
    path = ROOT / schema.DOCS_TABLE[0]
    text = path.read_text(encoding="utf-8")
    assert schema.with_results_table(text) == text, (
        f"{schema.DOCS_TABLE[0]}: the results table is out of date; run "
        "`python -m suitcase_jax.schema`"
    )


def test_every_variable_is_declared_completely():
    for v in schema.RESULTS:
        assert v.long_name
        assert (v.units is None) == (v.flags is not None), v.name  # flags have no units
        fill = v.fill
        assert np.isnan(fill) if np.dtype(v.dtype).kind == "f" else fill < 0
        if v.flags:
            assert len(v.flags[0]) == len(v.flags[1].split()), v.name
    assert len(set(schema.DATA_VARS)) == len(schema.DATA_VARS)
    for d in schema.DERIVED:
        assert d.name in FIELDS and FIELDS[d.name][1] == d.units
        assert set(d.depends_on) <= set(FIELDS)


def _layout():
    """The engine's lane layout and the source of every result variable (batch/lane.py)."""
    from suitcase_jax.batch import RESULT_FIELDS, lane_columns

    return lane_columns(), RESULT_FIELDS


def test_every_result_variable_has_one_source_in_the_lane():
    cols, fields = _layout()
    assert set(fields) == set(schema.DATA_VARS)
    for v in schema.RESULTS:
        field, index = fields[v.name]
        assert field in cols, v.name
        assert (index is None) == isinstance(cols[field], int), v.name
        if v.result is not None:  # a stacked result: its component is the schema's
            assert index == v.index, v.name


def test_results_round_trip_rows_to_file_columns():
    from suitcase_jax.batch import LaneState, lane_width, results_from_rows

    cols, fields = _layout()
    n = 5
    width = lane_width()
    rows = np.arange(n * width, dtype=np.float64).reshape(n, width) % 7
    res = results_from_rows(rows)
    assert tuple(res) == schema.RESULT_KEYS
    assert res["time_in_state"].shape == (n, 4)
    out = schema.file_columns(res, n)
    assert tuple(out) == schema.DATA_VARS
    for v in schema.RESULTS:
        field, index = fields[v.name]
        c = rows[:, cols[field]]
        want = (c if index is None else c[:, index]).astype(v.dtype)
        np.testing.assert_array_equal(out[v.name], want)
        assert out[v.name].dtype == np.dtype(v.dtype)
    handle = LaneState(np.zeros((n, 1)), rows).results()
    for k in res:
        np.testing.assert_array_equal(handle[k], res[k])


def test_file_columns_names_a_bad_shape():
    from suitcase_jax.batch import lane_width, results_from_rows

    res = results_from_rows(np.zeros((3, lane_width())))
    res["time_in_state"] = np.zeros((3, 3))
    with pytest.raises(RuntimeError, match="time_in_state of shape"):
        schema.file_columns(res, 3)


def test_initial_pytree():
    import jax

    ic = schema.Initial(beta0=np.array([0.1, 0.2]), omega0=0.0, chi0=np.array([0.0, 0.3]))
    assert ic.angle_given == "chi0" and ic.angle is ic.chi0
    assert len(jax.tree_util.tree_leaves(ic)) == 3  # psi0=None is no leaf
    assert schema.Initial(beta0=0.1).angle_given == "psi0" and schema.Initial(0.1).angle == 0.0
    assert tuple(schema.Initial._fields) == schema.INITIAL_NAMES
    for c in schema.INITIAL:
        assert schema.units_of(c.name) == c.units
    assert schema.units_of("v") == FIELDS["v"][1]
