"""The parts of our pythonfmu slaves' common base (``fmus.slavebase.UnitSlave``), one concern each.

``params`` (parameter declarations: :class:`~fmus.slave.params.Param`, switches, vectors),
``channels`` (the packed and memory channels of the time-varying fields), ``lifecycle``
(parameter checks, initialization, steps, state save/restore) and ``xml`` (the model description:
units, vendor annotations, InitialUnknowns, DefaultExperiment). Bundled into every FMU with
``slavebase.py``; they import nothing of ours but the contract.
"""
