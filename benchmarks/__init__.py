"""Speed measurements of trisitl (``trisitl bench``); never asserted in tests.

- :mod:`benchmarks.suite`: the suite, ``add_arguments(parser)`` / ``run(args)``
  for the ``trisitl bench`` subcommand, ``run_suite()`` returning one dict.
- :mod:`benchmarks.rotorpy_reference`: RotorPy measured in the same process
  (optional: the ``bench`` extra).
- :mod:`benchmarks.lockstep_speed`: the two SITL processes over UDP.
- :mod:`benchmarks.lockstep_profile`: where a lockstep step's time goes, per stage.
- :mod:`benchmarks.lockstep_timeline`: the critical path piece by piece, on one clock.
- :mod:`benchmarks.fleet_speed`: pairs side by side.
- :mod:`benchmarks.ekf_goals`: the EKF's accuracy goals of ``docs/estimation.md``.
"""
