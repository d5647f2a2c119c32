"""Monte Carlo robustness sweeps of the contact estimator over the reference simulator.

A sweep file (:mod:`cathsense.sweep.spec`) names the robot and the distributions; each
case (:mod:`cathsense.sweep.case`) perturbs the robot, simulates one contact and scores the
estimator on the nominal robot; executors (:mod:`cathsense.sweep.executor`) run chunks
locally or on Dask; :mod:`cathsense.sweep.store` keeps resumable results and
:mod:`cathsense.sweep.report` analyses them. See docs/sweep.md.

This package does I/O and multiprocessing, so it sits beside the pure core, not inside it.
"""

from cathsense.sweep.spec import SweepFileError, SweepSpec, load_sweep, parse_sweep

__all__ = ["SweepFileError", "SweepSpec", "load_sweep", "parse_sweep"]
