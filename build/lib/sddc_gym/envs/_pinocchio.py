"""Low-overhead RK4 of the networked arm through Pinocchio (the scalar env's integrator).

Same semantics and stage structure as :meth:`sddc_gym.arm.NetworkedArm.step` (which stays the
readable reference): ``M(qh)`` by CRBA and ``V + G`` at the held measurement by RNEA once per
interval, then ``4 n_sub`` calls of ``pinocchio.aba`` on preallocated arrays, with the RK4 glue
in Python floats. The controller torque is affine in the reference phase,
``tau(t) = S sin(omega t) + C cos(omega t) + D``, so each stage costs two multiply-adds.
About 3-7x faster than ``NetworkedArm.step``; see ``docs/environment.md``.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..arm import ArmParameters, build_pinocchio_model


class PinocchioIntegrator:
    """Scalar networked arm state ``(q, qd, qh, vh)`` advanced by RK4 on ``pinocchio.aba``.

    :param params: arm parameters.
    :param T: interval length (s).
    :param n_sub: RK4 substeps per interval.
    """

    def __init__(self, params: ArmParameters, T: float, n_sub: int) -> None:
        self.params = params
        self.model = build_pinocchio_model(params)
        self.data = self.model.createData()
        self.T = float(T)
        self.n_sub = int(n_sub)
        self.omega = 2.0 * math.pi * params.frequency
        h = self.T / self.n_sub
        j = np.arange(2 * self.n_sub + 1)
        self._sin_tab = np.sin(self.omega * (0.5 * h * j)).tolist()
        self._cos_tab = np.cos(self.omega * (0.5 * h * j)).tolist()
        amp, kp, kd, om = params.amplitude, params.kp, params.kd, self.omega
        # cmd = a_ref - Kp (qh - q_ref) - Kd (vh - v_ref) = cs sin + cc cos - Kp qh - Kd vh
        self._cs = -amp * om * om + kp @ amp
        self._cc = om * (kd @ amp)
        self._kp, self._kd = kp, kd
        self._qa = np.zeros(2)
        self._va = np.zeros(2)
        self._ta = np.zeros(2)
        self._zero = np.zeros(2)
        self.q = [0.0, 0.0]
        self.qd = [0.0, 0.0]
        self.qh = np.zeros(2)
        self.vh = np.zeros(2)

    def set_state(self, q: np.ndarray, qd: np.ndarray, qh: np.ndarray | None = None, vh: np.ndarray | None = None) -> None:
        """Set plant and held measurement (held defaults to the plant state)."""
        self.q = [float(q[0]), float(q[1])]
        self.qd = [float(qd[0]), float(qd[1])]
        self.qh = np.array(q if qh is None else qh, dtype=float)
        self.vh = np.array(qd if vh is None else vh, dtype=float)

    def step(self, t: float, delivered: bool, w: np.ndarray | None = None) -> None:
        """Advance one interval from ``t = t_k`` (in place), delivering the packet of ``t_k`` if asked."""
        if delivered:
            self.qh = np.array(self.q)
            self.vh = np.array(self.qd)
        model, data = self.model, self.data
        qh, vh = self.qh, self.vh
        M = pin.crba(model, data, qh)
        Mh = np.triu(M) + np.triu(M, 1).T
        bias = pin.rnea(model, data, qh, vh, self._zero)
        if w is not None:
            bias = bias + w
        S0, S1 = (Mh @ self._cs).tolist()
        C0, C1 = (Mh @ self._cc).tolist()
        D0, D1 = (Mh @ (-(self._kp @ qh) - (self._kd @ vh)) + bias).tolist()
        om = self.omega
        st, ct = math.sin(om * t), math.cos(om * t)
        sin_tab, cos_tab = self._sin_tab, self._cos_tab
        aba = pin.aba
        qa, va, ta = self._qa, self._va, self._ta
        x0, x1 = self.q
        y0, y1 = self.qd
        h = self.T / self.n_sub
        hh = 0.5 * h
        h6 = h / 6.0
        ta0, ta1 = S0 * st + C0 * ct + D0, S1 * st + C1 * ct + D1
        for i in range(self.n_sub):
            j = 2 * i + 1
            s = st * cos_tab[j] + ct * sin_tab[j]
            c = ct * cos_tab[j] - st * sin_tab[j]
            tb0, tb1 = S0 * s + C0 * c + D0, S1 * s + C1 * c + D1
            s = st * cos_tab[j + 1] + ct * sin_tab[j + 1]
            c = ct * cos_tab[j + 1] - st * sin_tab[j + 1]
            tc0, tc1 = S0 * s + C0 * c + D0, S1 * s + C1 * c + D1
            qa[0] = x0
            qa[1] = x1
            va[0] = y0
            va[1] = y1
            ta[0] = ta0
            ta[1] = ta1
            k1v0, k1v1 = aba(model, data, qa, va, ta).tolist()
            k2q0, k2q1 = y0 + hh * k1v0, y1 + hh * k1v1
            qa[0] = x0 + hh * y0
            qa[1] = x1 + hh * y1
            va[0] = k2q0
            va[1] = k2q1
            ta[0] = tb0
            ta[1] = tb1
            k2v0, k2v1 = aba(model, data, qa, va, ta).tolist()
            k3q0, k3q1 = y0 + hh * k2v0, y1 + hh * k2v1
            qa[0] = x0 + hh * k2q0
            qa[1] = x1 + hh * k2q1
            va[0] = k3q0
            va[1] = k3q1
            k3v0, k3v1 = aba(model, data, qa, va, ta).tolist()
            k4q0, k4q1 = y0 + h * k3v0, y1 + h * k3v1
            qa[0] = x0 + h * k3q0
            qa[1] = x1 + h * k3q1
            va[0] = k4q0
            va[1] = k4q1
            ta[0] = tc0
            ta[1] = tc1
            k4v0, k4v1 = aba(model, data, qa, va, ta).tolist()
            x0 = x0 + h6 * (y0 + 2.0 * k2q0 + 2.0 * k3q0 + k4q0)
            x1 = x1 + h6 * (y1 + 2.0 * k2q1 + 2.0 * k3q1 + k4q1)
            y0 = y0 + h6 * (k1v0 + 2.0 * k2v0 + 2.0 * k3v0 + k4v0)
            y1 = y1 + h6 * (k1v1 + 2.0 * k2v1 + 2.0 * k3v1 + k4v1)
            ta0, ta1 = tc0, tc1
        self.q = [x0, x1]
        self.qd = [y0, y1]
