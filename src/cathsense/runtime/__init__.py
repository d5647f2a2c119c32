"""The teleoperated system at run time: the loop, scenes, and plants over the models.

:mod:`cathsense.runtime.loop` (the 1 kHz loop and its safety), :mod:`~.scene` (tissue
scenes), :mod:`~.plants` (``quasistatic`` and ``cosserat`` plants for the ``sim`` robot
backend, registered on import), :mod:`~.system` (assembling a simulated system).
"""

from cathsense.runtime.loop import LoopConfig, LoopStats, Runtime, SafetyConfig, Snapshot
from cathsense.runtime.scene import Scene, SceneFileError, load_scene, parse_scene

__all__ = [
    "LoopConfig",
    "LoopStats",
    "Runtime",
    "SafetyConfig",
    "Scene",
    "SceneFileError",
    "Snapshot",
    "load_scene",
    "parse_scene",
]
