"""The commands of ``atmotether`` (:mod:`agents.cli`), one module each, shared with ``python -m scripts.<name>``.

Each module has ``add_arguments(parser)``, which declares its flags, and ``run(args, command)``, which checks
them (a mistake is an :class:`agents.errors.UserError`), runs the library and writes the outputs; ``command`` is
the command line, recorded in what it writes. The modules import only what their flags need, so that
``atmotether --help`` is quick; the work's imports are inside ``run``.

| command   | library                                                         |
|-----------|-----------------------------------------------------------------|
| reproduce | :mod:`tether_env.reproduction.report` (the paper's numbers and figures) |
| evaluate  | :mod:`agents.workbench.runner`, :mod:`agents.workbench.report` (paired evaluation)   |
| train     | :mod:`agents.workbench.training` (a run folder, :mod:`agents.workbench.runs`)        |
| tune      | :mod:`agents.workbench.tuning` (an Optuna study of a config's hyperparameters) |
| ship      | :mod:`agents.workbench.shipping` (a run into ``agents/models``)            |
| seeds     | :mod:`agents.workbench.seeds` (many seeds beside the LQR, across-seed IQM)  |
| compare   | :mod:`agents.workbench.policy_analysis` (learned policies against the LQR) |
| benchmark | :mod:`tether_env.benchmark` (speeds against CartPole-v1)          |
| feasibility | :mod:`agents.workbench.feasibility` (a lambda history where the LQR loses the probe) |
| tolerance | :mod:`agents.workbench.tolerance` (success against each plant error alone) |
"""
