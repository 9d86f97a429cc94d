"""Write ``campaign_reference_<version>.parquet``: the results of the two small campaigns that
``tests/test_campaign_reference.py`` compares with, as the installed hyperftc computes them.

    PYTHONPATH=<source tree of that release>/src python tests/data/make_campaign_reference.py
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

if __name__ == "__main__":
    import pandas as pd

    from hyperftc._version import __version__
    from hyperftc.experiments.campaign import Campaign, run_campaign
    from hyperftc.experiments.campaign.spec import read_document, resolve_campaign_path

    doc = read_document(resolve_campaign_path("quick"))
    real = dict(doc, conditions={"preset": "realistic"}, noise={"Q": 0.001})
    frames = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, c in (("ideal", Campaign.from_dict(doc, runs=4)),
                         ("realistic", Campaign.from_dict(real, runs=4, settling_time=30.0))):
            run_campaign(c, Path(tmp) / label, workers=1, report=False)
            df = pd.read_parquet(Path(tmp) / label / "results.parquet")
            df.insert(0, "campaign", label)
            frames.append(df)
    out = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent) \
        / f"campaign_reference_{__version__}.parquet"
    pd.concat(frames, ignore_index=True).to_parquet(out, index=False)
    print(f"wrote {out} ({sum(len(f) for f in frames)} rows)")
