"""Scalar twin of :class:`~sddc_gym.envs._pinocchio.PinocchioIntegrator` on the compiled kernel.

Used by ``ArmForkliftEnv(dynamics="compiled")``: the same interval semantics through
:func:`sddc_gym.kernels.arm_interval` with a batch of one, for throughput when Pinocchio's
per-call overhead from Python dominates (the kernel is held to Pinocchio's dynamics by tests).
"""

from __future__ import annotations

import numpy as np

from .. import kernels
from ..arm import ArmParameters


class CompiledIntegrator:
    """Scalar networked arm ``(q, qd, qh, vh)`` advanced by the compiled closed-form RK4.

    :param params: arm parameters.
    :param T: interval length (s).
    :param n_sub: RK4 substeps per interval.
    """

    def __init__(self, params: ArmParameters, T: float, n_sub: int) -> None:
        self.params = params
        self.T = float(T)
        self.n_sub = int(n_sub)
        self._p = kernels.pack_params(params)
        self._q = np.zeros((1, 2))
        self._qd = np.zeros((1, 2))
        self._qh = np.zeros((1, 2))
        self._vh = np.zeros((1, 2))
        self._w = np.zeros((1, 2))
        self._t = np.zeros(1)
        self._flag = np.zeros(1, dtype=bool)

    @property
    def q(self) -> list[float]:
        return self._q[0].tolist()

    @property
    def qd(self) -> list[float]:
        return self._qd[0].tolist()

    @property
    def qh(self) -> np.ndarray:
        return self._qh[0]

    @property
    def vh(self) -> np.ndarray:
        return self._vh[0]

    def set_state(self, q: np.ndarray, qd: np.ndarray, qh: np.ndarray | None = None, vh: np.ndarray | None = None) -> None:
        """Set plant and held measurement (held defaults to the plant state)."""
        self._q[0] = q
        self._qd[0] = qd
        self._qh[0] = q if qh is None else qh
        self._vh[0] = qd if vh is None else vh

    def step(self, t: float, delivered: bool, w: np.ndarray | None = None) -> None:
        """Advance one interval from ``t = t_k`` (in place), delivering the packet of ``t_k`` if asked."""
        self._t[0] = t
        self._flag[0] = delivered
        self._w[0] = 0.0 if w is None else w
        kernels.arm_interval(self._p, self._t, self._q, self._qd, self._qh, self._vh, self._w, self._flag, self.T, self.n_sub, False)
