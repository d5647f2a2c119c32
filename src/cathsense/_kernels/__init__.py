"""The numba kernels that several subpackages share, under public names.

Private to cathsense as a whole (the leading underscore), public inside: a kernel that more
than one subpackage calls lives here, next to its plain-Python reference, rather than
being reached into from another package's private module (PyElastica keeps its
``_linalg.py`` and ``_rotations.py`` the same way).

- :mod:`cathsense._kernels.kinematics`: constant-curvature transforms and their products
  (``compose``, ``unit_transform_uv``, ``forward_uv``, …).
- :mod:`cathsense._kernels.mean`: the mean form of the quasi-static balance, load poses
  and sensitivities (``point_pose``, ``load_sensitivity``, …).
"""
