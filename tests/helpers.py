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
