"""Speed measurements of trisitl (``trisitl bench``); never asserted in tests.

- :mod:`trisitl.bench.suite`: the suite, ``add_arguments(parser)`` / ``run(args)``
  for the ``trisitl bench`` subcommand, ``run_suite()`` returning one dict.
- :mod:`trisitl.bench.rotorpy_reference`: RotorPy measured in the same process
  (optional: the ``bench`` extra).
- :mod:`trisitl.bench.lockstep_speed`: the two SITL processes over UDP.
- :mod:`trisitl.bench.lockstep_profile`: where a lockstep step's time goes, per stage.
- :mod:`trisitl.bench.lockstep_timeline`: the critical path piece by piece, on one clock.
- :mod:`trisitl.bench.fleet_speed`: pairs side by side.
- :mod:`trisitl.bench.ekf_goals`: the EKF's accuracy goals of ``docs/estimation.md``.
- :mod:`trisitl.bench.kernel_cost`: the compiled kernels against their source, and their compile cost.
"""
