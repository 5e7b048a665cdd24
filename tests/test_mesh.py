"""position_ids: bit-identical positions share an id, in order of first occurrence."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from meshprep import mesh as mesh_module
from meshprep.mesh import position_ids


def _reference_ids(positions: np.ndarray) -> np.ndarray:
    seen: dict[tuple, int] = {}
    return np.array([seen.setdefault(tuple(x + 0.0 for x in p), len(seen)) for p in positions.tolist()])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(*[st.sampled_from([0.0, -0.0, 1.0, 0.5, 1e-300, -2.0, 3.25])] * 3),
                min_size=1, max_size=40))
def test_ids_match_a_dictionary_of_positions(rows):
    positions = np.array(rows, dtype=float)
    assert np.array_equal(position_ids(positions), _reference_ids(positions))


def test_a_hash_collision_falls_back_to_exact_rows(monkeypatch):
    positions = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]])
    real_unique = np.unique
    calls = []

    def colliding_unique(values, **kwargs):  # every key collides on the first call
        calls.append(values.dtype)
        if values.dtype == np.uint64:
            values = np.zeros_like(values)
        return real_unique(values, **kwargs)

    monkeypatch.setattr(mesh_module.np, "unique", colliding_unique)
    assert position_ids(positions).tolist() == [0, 1, 2, 1]
    assert calls[0] == np.uint64 and len(calls) == 2  # hashed keys, then the exact rows
