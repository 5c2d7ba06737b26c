"""Coupling schemes between the structure and the fluid unit (preCICE's cplscheme/ and
acceleration/ as models).

* :mod:`.exchange`: the load map and the motion map with their buffers and channels.
* :mod:`.explicit`: serial staggered coupling (both orders) and its stability limit.
* :mod:`.implicit`: implicit coupling with rollback and its convergence measure.
* :mod:`.acceleration`: constant relaxation, Aitken, IQN-ILS.

Theory: docs/coupling.md.
"""
