"""The identification budget (``hyperftc.experiments.budget``, docs/control.md Sec. 8).

| check | what it verifies |
|---|---|
| latency costs the loss | the known-loss oracle told at the onset holds a 0.38 loss in realistic level flight; told 0.1 s later it does not, in the same realisations |
| input | an empty row set or runs too short for the criterion are refused with a ConfigError |
"""

from __future__ import annotations

import pytest

from hyperftc.errors import ConfigError
from hyperftc.experiments.budget import format_budget, identification_budget

ORACLE = {"name": "l1", "compensation": "known"}


def test_knowing_the_loss_later_costs_it():
    rows = {"at once": {**ORACLE, "label": "o0"},
            "0.1 s late": {**ORACLE, "known_latency": 0.1, "label": "o100"}}
    share = identification_budget(rows, (0.38,), seeds=(1,), onsets=(40.0, 73.0), after=30.0,
                                  workers=1)
    assert share.attrs["realisations"] == 2
    assert float(share.sel(row="at once", loss=0.38)) == 1.0
    assert float(share.sel(row="0.1 s late", loss=0.38)) == 0.0
    text = format_budget(share)
    assert "of 2 realisations" in text and "0.1 s late" in text


@pytest.mark.parametrize("kw", [{"rows": {}}, {"after": 10.0}])
def test_budget_input_is_checked(kw):
    with pytest.raises(ConfigError):
        identification_budget(**{"losses": (0.3,), "seeds": (1,), "onsets": (40.0,), **kw})
