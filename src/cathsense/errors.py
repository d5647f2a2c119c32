"""The one base of every exception cathsense raises on purpose.

Each error class derives from :class:`CathsenseError` and, where callers already
catch a builtin, also from that builtin (as python-can's ``CanError`` family does)::

    Exception
     +-- CathsenseError
         +-- input files and values (also ValueError): RobotFileError, SceneFileError,
         |   SweepFileError, StudyFileError, LogFormatError, CalibrationError,
         |   CalibrationFileError, ScriptError, ProtocolError, StoreCorruptError,
         |   SimulationError (ConvergenceError, ImpossibleRequestError)
         +-- CLIError: a bad command-line argument (cathsense.cli.common)
         +-- devices and I/O at run time (also RuntimeError): RobotBackendError, GloveError,
         |   MasterError, RecordingError
         +-- solvers (also RuntimeError): RodSolveError, HoldError
         +-- the study's refusals (also RuntimeError): RestRefusedError,
         |   ChecklistRefusedError, TrialAbortedError
         +-- MissingExtraError (also ImportError): an optional extra is not installed

The policy: a ``CathsenseError`` is a condition the message explains (a bad file, a
bad value, a device that failed, a solve that did not converge), so the command line
prints it on one line and exits 2. Any other exception is a bug: ``cathsense`` reports
it as one, with ``CATHSENSE_DEBUG=1`` for the traceback. Other code may still raise a
plain ``ValueError`` for a programming error (a wrong shape handed to a pure
function); that is deliberately not a ``CathsenseError``.
"""

from __future__ import annotations


class CathsenseError(Exception):
    """Base class of every error cathsense raises on purpose; its message names the cause."""
