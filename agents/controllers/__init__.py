"""The controllers: the LQR reference, the constant-trim baseline, trained SB3 policies and residual
policies, policies brought from outside, and the registry that names them (:mod:`agents.controllers.registry`).

This layer imports nothing of :mod:`agents.workbench` or :mod:`agents.cli`: a controller is usable from a
notebook with only ``tether_env`` and this package. A new controller is a module here and one entry in
:data:`agents.controllers.registry.AGENT_SPECS`.
"""
