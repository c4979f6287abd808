"""The numba CPU kernels, apart from the math they stand in for.

A math module (``eventvo.events.voxel``, ``eventvo.ba``, ``eventvo.model.correlation``, ...) keeps
the torch code, which runs on any device and is the reference; where an operation is run on the CPU
without gradients it calls the kernel from here instead, under :func:`numba_applies`. The modules:

- :mod:`~eventvo.kernels.dispatch`: :func:`numba_applies` (when a kernel may stand in) and
  :func:`index_array` (indices as the kernels take them);
- :mod:`~eventvo.kernels.geometry`: SE(3) and projective operations (pair motions, retraction,
  keyframe flow), shared by BA and the tracker;
- :mod:`~eventvo.kernels.ba`: the bundle adjustment's linearisation, pose blocks and solve;
- :mod:`~eventvo.kernels.network`: correlation, soft aggregation, instance norm;
- :mod:`~eventvo.kernels.voxel`, :mod:`~eventvo.kernels.undistort`: voxel grids, undistortion;
- :mod:`~eventvo.kernels.events`: the readers' decoders, the text writer, the refractory filter;
- :mod:`~eventvo.kernels.sim`: the simulator's threshold crossings and renderer.

A base layer: the kernels import nothing of eventvo but the base (``eventvo.rigid``), so every
layer may call them. The dispatch helpers are loaded on first use, because they need torch and the
readers' kernels must not load it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

_LAZY = {"index_array": ".dispatch", "numba_applies": ".dispatch"}

__all__ = ["index_array", "numba_applies"]

__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())

if TYPE_CHECKING:
    from .dispatch import index_array, numba_applies
