"""The upstream unit stepped ahead in blocks in the master's process
(``simulation.AheadUnit``).  Oracle: the step-by-step loop (``AHEAD_BLOCK = 1``) of the
same build; the results must be bit-identical (the vehicle has no inputs: only the order
of the two models' work changes).  The block logic itself against a unit that counts its
steps."""
from __future__ import annotations

import numpy as np
import pytest

from railcosim import simulation
from railcosim.fmu import FmuError
from railcosim.runner import execute, prepare
from railcosim.simulation import AheadUnit, Unit

from fmi_helpers import paper_scenario


_scenario = paper_scenario


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_blocks_ahead_equal_the_step_by_step_loop_bit_for_bit(fmu_paths, coupling,
                                                              monkeypatch):
    # 300 steps: one block of 256 and one of 44
    plan = prepare(_scenario(fmu_paths, **{"run.coupling": coupling}))
    fills = []
    real_fill = AheadUnit._fill
    monkeypatch.setattr(AheadUnit, "_fill",
                        lambda self, k, h: (fills.append(k), real_fill(self, k, h)))
    ahead = execute(plan, pipeline=False)
    assert fills == [0, 256]
    monkeypatch.setattr(simulation, "AHEAD_BLOCK", 1)
    fills.clear()
    plain = execute(plan, pipeline=False)
    assert fills == []
    assert ahead.columns == plain.columns
    assert np.array_equal(ahead.data, plain.data)


class _Counting(Unit):
    """Output after step k: k + 1; fails at step ``fail_at``; records the times it got."""

    def __init__(self, fail_at=None):
        self.name, self.output_names = "counting", ["k"]
        self.input_names, self.input_values = [], []
        self.step_seconds = self.exchange_seconds = 0.0
        self.times, self.fail_at, self._k = [], fail_at, 0

    def do_step(self, t, h):
        self.times.append(t)
        if len(self.times) - 1 == self.fail_at:
            raise FmuError(f"counting: failed at t = {t}")
        self._k = len(self.times)

    def read_outputs(self):
        return np.array([float(self._k)])


def test_blocks_stop_at_the_checkpoints_and_at_the_end():
    h, n = 1e-3, 35
    unit = _Counting()
    ahead = AheadUnit(unit, n, block=64, align=10)
    stepped = []
    for k in range(n):
        ahead.do_step(k * h, h)
        assert ahead.read_outputs()[0] == k + 1
        stepped.append(len(unit.times))
    # the unit is never past the next multiple of 10 (a checkpoint) nor past the end
    assert stepped == [min(n, (k // 10 + 1) * 10) for k in range(n)]
    assert unit.times == [k * h for k in range(n)]      # the loop's own t_k = k h


def test_a_failure_ahead_is_raised_when_the_loop_reaches_its_step():
    h = 1e-3
    unit = _Counting(fail_at=7)
    ahead = AheadUnit(unit, 100, block=64)
    for k in range(7):
        ahead.do_step(k * h, h)
        assert ahead.read_outputs()[0] == k + 1
    with pytest.raises(FmuError, match="failed at t = 0.007"):
        ahead.do_step(7 * h, h)
    assert len(unit.times) == 8                          # nothing stepped after it
    with pytest.raises(FmuError):                        # and it stays failed
        ahead.do_step(8 * h, h)
    assert len(unit.times) == 8
