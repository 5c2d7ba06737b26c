"""Implicit (iterative) coupling with FMU rollback: constant relaxation, Aitken, IQN-ILS.

Each communication step [t, t+dt] is a fixed-point problem on the interface motion at t+dt, seen at
the fluid elements, X = [u_f, v_f] (preCICE's serial-implicit scheme, fluid first):

    X  --fluid.doStep(t, dt) with motion X-->  p(t+dt)  --map-->  structure.doStep(t, dt)
       --map-->  X~ = H(X),      residual r = X~ - X.

Both FMUs are saved at t (fmi2GetFMUstate) and restored before every repeat (fmi2SetFMUstate). The
next iterate comes from an accelerator acting on the residual, in a space where displacement and
velocity are each scaled by their norm at the first iteration (so neither dominates):

* ``constant``: X <- X + omega r
* ``aitken``:   X <- X + omega_k r, omega_k = -omega_{k-1} r_{k-1}.(r_k - r_{k-1}) / |r_k - r_{k-1}|^2
* ``iqn-ils``:  interface quasi-Newton with an inverse Jacobian from least squares (Degroote et al.
                2009): V = [Δr], W = [ΔX~] (differences of successive iterates, optionally reusing the
                columns of ``reuse`` previous steps), c = argmin |V c + r_k|, X <- X~_k + W c.

Convergence (relative, per data, preCICE semantics): |r| <= tol_motion |X~| for the motion and
|p_k - p_{k-1}| <= tol_pressure |p_k| for the fluid pressure (both hold trivially when the data are
zero). Theory: docs/coupling.md §4.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from .fmu import UnitError

ACCELERATORS = ("constant", "aitken", "iqn-ils")


class CouplingError(ValueError):
    """The coupling asked for cannot be done with these units (e.g. no state rollback)."""


@dataclass
class ImplicitOptions:
    accelerator: str = "iqn-ils"
    omega: float = 0.5            # constant relaxation / first Aitken and IQN-ILS step
    tol_motion: float = 1e-8
    tol_pressure: float = 1e-8
    max_iterations: int = 50
    reuse: int = 0                # IQN-ILS: previous steps whose columns are reused

    @classmethod
    def from_case(cls, table: dict, where: str = "[coupling.implicit]"):
        from .case import CaseError

        known = cls.__dataclass_fields__
        for k in table:
            if k not in known:
                raise CaseError(f"{where} {k}: unknown key (allowed: {', '.join(known)})")
        opts = cls(**table)
        if opts.accelerator not in ACCELERATORS:
            raise CaseError(f"{where} accelerator: expected one of {', '.join(ACCELERATORS)}, "
                            f"got {opts.accelerator!r}")
        if not 0 < opts.omega <= 1:
            raise CaseError(f"{where} omega: expected 0 < omega <= 1, got {opts.omega!r}")
        for k in ("tol_motion", "tol_pressure"):
            if not getattr(opts, k) > 0:
                raise CaseError(f"{where} {k}: expected a tolerance > 0, got {getattr(opts, k)!r}")
        if int(opts.max_iterations) < 1 or int(opts.reuse) < 0:
            raise CaseError(f"{where} max_iterations >= 1 and reuse >= 0 expected")
        return opts


@dataclass
class ImplicitCoupling:
    """Iterates each communication step of a :class:`Master` to convergence."""

    options: ImplicitOptions = field(default_factory=ImplicitOptions)
    iterations: list = field(default_factory=list)   # iterations per step
    _old: list = field(default_factory=list)         # IQN-ILS columns of previous steps
    _last_VW: tuple | None = None
    _omega: float = 0.0

    def get_state(self) -> dict:
        """Copy of the accelerator's memory (iterations so far, IQN-ILS columns, Aitken omega)."""
        return copy.deepcopy({k: v for k, v in vars(self).items() if k != "options"})

    def set_state(self, state: dict) -> None:
        vars(self).update(copy.deepcopy(state))

    def check(self, master) -> None:
        for unit in (master.s, master.f):
            if not unit.can_save_state:
                raise CouplingError(f"{unit.label} cannot save and restore its state "
                                "(canGetAndSetFMUstate is false): implicit coupling needs rollback; "
                                "use coupling.scheme = \"explicit\"")

    def step(self, master, dt: float) -> int:
        """One implicit communication step; returns the number of iterations."""
        o = self.options
        s, f, t = master.s, master.f, master.t
        nf = f.n
        saved_f, saved_s = f.get_state(), s.get_state()
        try:
            X = np.concatenate([master.u_f.ravel(), master.v_f.ravel()])   # predictor: motion at t
            scale = None
            p_prev = None
            R, Xt_hist = [], []
            omega = o.omega
            self._last_VW = None
            for k in range(1, int(o.max_iterations) + 1):
                if k > 1:
                    f.set_state(saved_f)
                    s.set_state(saved_s)
                master.u_f[...] = X[:3 * nf].reshape(nf, 3)
                master.v_f[...] = X[3 * nf:].reshape(nf, 3)
                master.send_motion()
                f.do_step(t, dt)
                master._loads_to_structure()
                s.do_step(t, dt)
                master._motion_from_structure()
                Xt = np.concatenate([master.u_f_new.ravel(), master.v_f_new.ravel()])
                r = Xt - X
                p = master.p_f.copy()
                if scale is None:
                    su = np.linalg.norm(Xt[:3 * nf]) or 1.0
                    sv = np.linalg.norm(Xt[3 * nf:]) or 1.0
                    scale = np.concatenate([np.full(3 * nf, 1 / su), np.full(3 * nf, 1 / sv)])
                ok_m = np.linalg.norm(r) <= o.tol_motion * np.linalg.norm(Xt)
                ok_p = p_prev is not None and (np.linalg.norm(p - p_prev)
                                               <= o.tol_pressure * np.linalg.norm(p))
                if ok_m and (ok_p or k == 1 and not np.any(r)):
                    break
                p_prev = p
                rs, Xs = r * scale, Xt * scale
                R.append(rs)
                Xt_hist.append(Xs)
                X = self._next(X * scale, Xs, R, Xt_hist, omega) / scale
                if o.accelerator == "aitken" and len(R) >= 2:
                    omega = self._omega
            else:
                raise UnitError(f"implicit coupling did not converge in {o.max_iterations} "
                                f"iterations at t = {t:.9g} s (motion residual "
                                f"{np.linalg.norm(r) / max(np.linalg.norm(Xt), 1e-300):.2e}); "
                                "raise coupling.implicit.max_iterations or reduce dt")
            if o.accelerator == "iqn-ils" and o.reuse > 0 and self._last_VW is not None:
                self._old.insert(0, self._last_VW)
                del self._old[o.reuse:]
        finally:
            f.free_state(saved_f)
            s.free_state(saved_s)
        self.iterations.append(k)
        return k

    # --- accelerators (scaled space) ------------------------------------------------------------------
    def _next(self, X, Xt, R, Xt_hist, omega):
        o = self.options
        r = R[-1]
        if o.accelerator == "constant" or len(R) == 1 and not (o.accelerator == "iqn-ils" and self._old):
            if o.accelerator == "aitken":
                self._omega = omega
            return X + omega * r
        if o.accelerator == "aitken":
            dr = R[-1] - R[-2]
            den = dr @ dr
            self._omega = -omega * (R[-2] @ dr) / den if den > 0 else omega
            return X + self._omega * r
        # IQN-ILS: columns newest first
        V = [R[-1] - R[i] for i in range(len(R) - 2, -1, -1)]
        W = [Xt_hist[-1] - Xt_hist[i] for i in range(len(R) - 2, -1, -1)]
        V = np.array(V).T if V else np.zeros((r.size, 0))
        W = np.array(W).T if W else np.zeros((r.size, 0))
        if V.shape[1]:
            self._last_VW = (V, W)
        for Vo, Wo in self._old:
            V = np.hstack([V, Vo])
            W = np.hstack([W, Wo])
        if V.shape[1] == 0:
            return X + omega * r
        c, *_ = np.linalg.lstsq(V, -r, rcond=1e-12)
        return Xt + W @ c
