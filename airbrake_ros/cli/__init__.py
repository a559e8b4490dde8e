"""The ``airbrake`` command line: argparse and printing only. Every sub-command is a thin
call of ``runner`` (experiments over DDS) or ``analysis`` (offline work), so what the
command does is also reachable from Python and from the tests.
"""
