"""Stability analysis and gain synthesis for the IDA-PBC teleoperator (issue 3).

Three independent judges of a gain set, which must agree:

* :mod:`.theorem1` -- the paper's Theorem 1 (eqs. (40)–(41)) checked *as printed*; it is infeasible for
  every gain (docs/errata.md §5) and says why.
* :mod:`.certificate` -- the correct delay-dependent Lyapunov-Krasovskii certificate in reduced
  coordinates (docs/theory.md §1-§4), built on the generic LMI engine :mod:`.lmi`.
* :mod:`.spectrum` -- the characteristic roots of the linearised delayed loop for constant delays
  (Chebyshev collocation of the infinitesimal generator + Newton).

:mod:`.uncertainty` computes the inertia / beta / delay box from the arm model, :mod:`.synthesis`
searches gains, :mod:`.cli` is the ``teleop-drake stability`` command.
"""
