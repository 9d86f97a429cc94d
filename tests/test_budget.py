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


def test_budget_cli(capsys):
    """The command: counts as JSON for a tiny table; bad input refused in one line, exit 2."""
    import json

    from hyperftc.cli.main import main

    assert main(["budget", "--loss", "0.2", "--seeds", "1", "--onsets", "1", "--after", "25",
                 "--controller", "l1", "--json", "--workers", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["realisations"] == 1 and out["losses"] == [0.2]
    assert set(out["held"]) == {"oracle, latency 0", "oracle, latency 20 ms", "oracle, latency 50 ms", "l1"}
    assert out["held"]["oracle, latency 0"] == [1]  # a 0.2 loss known at once is held
    for bad in (["--scenario", "nope"], ["--loss", "1.5"], ["--controller", "zzz"], ["--after", "5"]):
        assert main(["budget", *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
