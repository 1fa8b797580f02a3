"""A reader that closes the pipe early (``comfort-irl tracks | head -1``) ends the command quietly:
no error line, no traceback, the status a Unix tool killed by SIGPIPE gives (141)."""

from __future__ import annotations

import subprocess
import sys


import pytest


@pytest.mark.parametrize("argv", [["tracks"], ["config", "--profile", "quick"]])  # each printed at once or buffered to the end
def test_a_closed_stdout_ends_the_command_quietly(argv):
    # the command's stdout is a pipe whose reader has gone before anything is written
    proc = subprocess.Popen([sys.executable, "-m", "comfort_irl.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141, err
    assert err.decode() == ""
