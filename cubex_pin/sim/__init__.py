"""Pieces of the nonlinear closed-loop simulator; :mod:`cubex_pin.simulate` assembles them.

``plant``    the true cube: Pinocchio ABA, motor model, wheel friction, pushes, RKMK4 step
``sensors``  measurement hook: true state, noise, first-order lag (estimators plug in here)
``result``   :class:`SimulationResult`: recorded arrays, summary metrics, JSON/CSV/NPZ
``plots``    PNG figures of a result (matplotlib, imported lazily)
"""
