"""The novelty log (``containers/behavior_log.py``): appends in order, a ring past its capacity."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from edocs_jax.containers import behavior_log


def test_a_novelty_log_appends_in_order_and_past_its_capacity_overwrites_its_oldest_rows():
    """``behavior_log.log_add``: finite rows appended in order; past the capacity (which the runs
    never reach, as the whole-run test checks) a ring over the oldest rows."""

    rows = np.arange(14, dtype=np.float32).reshape(7, 2)
    keep = np.array([True, True, False, True, True, True, True])
    log = jax.jit(behavior_log.log_add)(behavior_log.log_init(4, 2), jnp.asarray(rows), jnp.asarray(keep))
    expected, count = np.zeros((4, 2), np.float32), 0
    for row, ok in zip(rows, keep):
        if ok:
            expected[count % 4] = row
            count += 1
    assert int(log.count) == count == 6
    np.testing.assert_array_equal(log.descriptors, expected)  # rows 5, 6 over the oldest two, 0 and 1
    assert np.asarray(log.valid).all()
    nan_row = jax.jit(behavior_log.log_add)(log, jnp.asarray([[np.nan, 1.0]]))  # the default keep: finite rows
    assert int(nan_row.count) == 6
    np.testing.assert_array_equal(nan_row.descriptors, expected)
