"""Reporting: everything rendered from cards alone, nothing re-measured.

    aggregates.py   µRMSE, DEE2 / mCE-15 / mRR-15, PGD AUC, pose summaries
    tables.py       the tables of a dataset / split and their text formats
    figures.py      heatmaps, bars, curves, trajectories, qualitative panels
    page.py         the leaderboard page (templates/: its HTML, CSS and JS)
    report.py       `rbsfm report`: all of the above, into a folder
    gate.py         `rbsfm check`: baselines, tolerances, verdicts (the CI gate)
    published.json  the papers' figures, shown apart and never ranked

It imports neither the harness nor the measuring code.
"""
