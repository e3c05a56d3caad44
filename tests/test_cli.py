"""The command-line tool."""

from rrc_opt.cli import main


def test_command_line_runs_an_episode(capsys):
    assert main(["run", "--level", "1", "--duration", "2", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "result: reward" in out and "plan 1:" in out and "episode over" in out
    assert main(["run", "--duration", "-1"]) == 2
