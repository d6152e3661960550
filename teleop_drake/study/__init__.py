"""The paper's comparative study (Section 4): plan, runner, Monte Carlo, claims, figures, report, Table II.

``teleop-drake reproduce`` (:mod:`.cli`) runs it; the ``analysis/*.py`` scripts run one part each.
"""
