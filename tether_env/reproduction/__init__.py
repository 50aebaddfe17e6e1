"""The paper's reproduction, an application of :mod:`tether_env.analysis`: the report of equilibria, modes,
controllability, the LQR and its closed-loop runs beside the paper's numbers (:mod:`~tether_env.reproduction.report`,
its text and figures), and the whole-orbit study of the paper's continuous LQR with the thrust held
(:mod:`~tether_env.reproduction.orbit`). ``atmotether reproduce`` runs it. Nothing in the environment or the
agents imports this package."""
