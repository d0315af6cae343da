"""Where in the gait a push fells a walk (training.pushphase): the records of the PD walk's
pushes, their phases by hand, and the table's counts."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.pd import PDController
from training.pushphase import main, phase_table, push_phases


def test_records_and_table_of_the_pd_walks_pushes(tmp_path, capsys):
    # PD falls after backward pushes of 15 N s (the suite: 0 %): each of its episodes ends
    # with one fallen push, which is its last
    recs = push_phases(PDController(), "push_back_15", episodes=4, seed=3, seconds=8.0)
    assert recs and {r["env"] for r in recs} == set(range(4))
    for e in range(4):
        mine = sorted((r for r in recs if r["env"] == e), key=lambda r: r["step"])
        assert [r["fell"] for r in mine] == [False] * (len(mine) - 1) + [True]
        assert mine[-1]["fell_after"] >= 0
        # the suite's pushes come 3 to 5 s apart, the first 3 to 5 s after the reset
        steps = [r["step"] for r in mine]
        assert 299 <= steps[0] <= 500 and all(299 <= b - a <= 501 for a, b in zip(steps, steps[1:]))
    rows = {label.strip(): (count, share) for label, count, share in phase_table(recs)}
    assert rows["all"] == (len(recs), pytest.approx(np.mean([r["fell"] for r in recs])))
    assert rows["double support"][0] + rows["flight"][0] + rows["single support"][0] == len(recs)
    bins = [count for label, (count, _) in rows.items() if "after touchdown" in label]
    assert sum(bins) == rows["single support"][0]
    out = tmp_path / "pushes.json"
    assert main(["--policy", "pd", "--episodes", "2", "--json", str(out)]) == 0
    assert "| phase at the push | pushes | fell |" in capsys.readouterr().out and out.exists()
    with pytest.raises(ValueError, match="has no pushes"):
        push_phases(PDController(), "flat", episodes=1)
