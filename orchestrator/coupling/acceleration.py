"""Accelerators of the implicit coupling's fixed-point iteration X -> H(X) on the interface motion.

One interface: ``initialize()`` at the start of each communication step, ``accelerate(X, Xt, r)``
with the iterate X, its image Xt = H(X) and the residual r = Xt - X (all in the scaled space of
:mod:`orchestrator.coupling.implicit`) returning the next iterate, ``end_step()`` once the step has
converged, and ``get_state``/``set_state`` for checkpoints (what survives from step to step).

* :class:`ConstantRelaxation`: X <- X + omega r.
* :class:`Aitken`: X <- X + omega_k r, omega_k = -omega_{k-1} r_{k-1}.(r_k - r_{k-1}) / |r_k - r_{k-1}|^2
  (Irons & Tuck 1969; Küttler & Wall 2008), omega_1 = omega.
* :class:`IQNILS`: interface quasi-Newton, inverse Jacobian from least squares (Degroote, Bathe &
  Vierendeels 2009): V = [Δr], W = [ΔXt] (differences to the newest iterate, newest first, then the
  columns of the ``reuse`` previous steps), c = argmin |V c + r_k|, X <- Xt_k + W c; the first
  iteration of a step without reused columns relaxes with omega.

Theory: docs/coupling.md §4.
"""
from __future__ import annotations

import copy

import numpy as np


class ConstantRelaxation:
    def __init__(self, omega: float):
        self.omega = omega

    def initialize(self) -> None:
        pass

    def accelerate(self, X, Xt, r):
        return X + self.omega * r

    def end_step(self) -> None:
        pass

    def get_state(self) -> dict:
        return {}

    def set_state(self, state: dict) -> None:
        pass


class Aitken(ConstantRelaxation):
    def initialize(self) -> None:
        self._omega = self.omega
        self._r_prev = None

    def accelerate(self, X, Xt, r):
        if self._r_prev is not None:
            dr = r - self._r_prev
            den = dr @ dr
            if den > 0:
                self._omega = -self._omega * (self._r_prev @ dr) / den
        self._r_prev = r
        return X + self._omega * r


class IQNILS(ConstantRelaxation):
    def __init__(self, omega: float, reuse: int = 0):
        super().__init__(omega)
        self.reuse = int(reuse)
        self._old = []            # (V, W) of previous steps, newest first
        self._last_VW = None      # this step's newest columns

    def initialize(self) -> None:
        self._R, self._Xt = [], []
        self._last_VW = None

    def accelerate(self, X, Xt, r):
        R, H = self._R, self._Xt
        R.append(r)
        H.append(Xt)
        if len(R) == 1 and not self._old:
            return X + self.omega * r
        V = [R[-1] - R[i] for i in range(len(R) - 2, -1, -1)]
        W = [H[-1] - H[i] for i in range(len(R) - 2, -1, -1)]
        V = np.array(V).T if V else np.zeros((r.size, 0))
        W = np.array(W).T if W else np.zeros((r.size, 0))
        if V.shape[1]:
            self._last_VW = (V, W)
        for Vo, Wo in self._old:
            V = np.hstack([V, Vo])
            W = np.hstack([W, Wo])
        if V.shape[1] == 0:
            return X + self.omega * r
        c, *_ = np.linalg.lstsq(V, -r, rcond=1e-12)
        return Xt + W @ c

    def end_step(self) -> None:
        if self.reuse > 0 and self._last_VW is not None:
            self._old.insert(0, self._last_VW)
            del self._old[self.reuse:]

    def get_state(self) -> dict:
        return copy.deepcopy({"old": self._old})

    def set_state(self, state: dict) -> None:
        self._old = copy.deepcopy(state["old"])


ACCELERATORS = {"constant": ConstantRelaxation, "aitken": Aitken, "iqn-ils": IQNILS}


def make_accelerator(name: str, omega: float, reuse: int = 0):
    """The accelerator called ``name`` (a key of ACCELERATORS)."""
    if name == "iqn-ils":
        return IQNILS(omega, reuse)
    return ACCELERATORS[name](omega)
