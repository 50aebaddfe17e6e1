"""Helpers shared by the test modules."""

import pytest

from agents.cli.common import run_cli


def cli_error(main, argv, capsys) -> str:
    """Run ``main`` as the command line does; the one line it printed (asserting exit status 2)."""
    with pytest.raises(SystemExit) as exc:
        run_cli(main, argv, prog="prog")
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("prog: error: ") and "Traceback" not in err, err
    return err


def record_commit_order(monkeypatch, module, name: str) -> list[str]:
    """Patch the provenance's ``git_commit`` to return ``"commit N"`` on its N-th call and ``module.name`` (a
    command's long work) to run as before; the events in their order ("commit" and "work"), so that a test can
    check that a command records the code at its start, not at its end."""
    from tether_env import provenance

    events: list[str] = []
    work = getattr(module, name)

    def commit() -> str:
        events.append("commit")
        return f"commit {events.count('commit')}"

    def recorded(*args, **kwargs):
        events.append("work")
        return work(*args, **kwargs)

    monkeypatch.setattr(provenance, "git_commit", commit)
    monkeypatch.setattr(module, name, recorded)
    return events
