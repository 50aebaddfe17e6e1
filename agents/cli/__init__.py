"""The command line, the top floor of ``agents``: ``atmotether COMMAND ...`` (:mod:`agents.cli.main`), one
module per command in :mod:`agents.cli.commands`, and the plumbing they share (:mod:`agents.cli.common`).
Nothing below this package imports it."""
