"""The command line itself: ``airbrake --version``, a help text on every option of every
subcommand, and the progress output of the long commands (a bar on a terminal, plain
lines in a log)."""
import argparse
import io
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from airbrake_ros.cli import progress
from airbrake_ros.cli.main import build_parser


def options_without_help(parser: argparse.ArgumentParser, path=("airbrake",)):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from options_without_help(sub, path + (name,))
        elif action.help is None and not isinstance(action, argparse._HelpAction):
            yield " ".join(path) + " " + "/".join(action.option_strings or [action.dest])


def test_version():
    out = subprocess.run([str(Path(sys.executable).parent / "airbrake"), "--version"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"airbrake {metadata.version('airbrake_ros')}"


def test_every_option_has_a_help_text():
    assert list(options_without_help(build_parser())) == []


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_is_a_bar_on_a_terminal_and_lines_in_a_log(monkeypatch):
    tty = Terminal()
    bar = progress.Progress("robustness", stream=tty)
    for done in range(1, 5):
        bar(done, 4, f"variant {done}")
    bar.close()
    assert tty.getvalue().count("\r") == 4 and tty.getvalue().endswith("\n")
    assert "[" + "#" * progress.WIDTH + "] 100 % 4/4 variant 4" in tty.getvalue()

    log = io.StringIO()
    clock = iter([0.0, 1.0, 2.0, 6.0, 7.0])
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    lines = progress.Progress("suite", stream=log)
    for done in range(1, 6):
        lines(done, 5, f"scenario {done}")
    lines.close()
    # the first, then one after LINE_PERIOD_S, and the last: no bar, no carriage return
    assert log.getvalue().splitlines() == ["suite: 1/5 scenario 1", "suite: 4/5 scenario 4",
                                           "suite: 5/5 scenario 5"]
