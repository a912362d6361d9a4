"""A stored raw value the declared range no longer holds stops `follow` with one line naming
the trial, the feature, the value and the range — never a silent state 0."""

from dataclasses import replace

import pytest

from graspaff.compiler.tabulate import BuildError
from graspaff.simulate_measured import measured_truth, simulate_measured

from tests.measured.conftest import started_follower
from tests.measured.schemas import learned


def test_a_value_outside_the_range_is_one_line_not_state_zero(tmp_path):
    s = learned()
    trials = simulate_measured(measured_truth(s, seed=3), seed=3, n_trials=200)
    with started_follower(tmp_path, s, trials) as f:
        m = s.variables[0].measure
        inside = replace(trials[0], trial_id=9001, values=(m.lo, *trials[0].values[1:]))
        assert f._codes(inside)[0] == 0                     # the range's low end: state 1
        far = m.hi + 1.0
        bad = replace(trials[0], trial_id=9002, values=(far, *trials[0].values[1:]))
        with pytest.raises(BuildError) as e:
            f._codes(bad)
        msg = str(e.value)
        assert "\n" not in msg and "trial 9002" in msg and s.names[0] in msg
        assert f"{far:g}" in msg and f"[{m.lo:g}, {m.hi:g}]" in msg
