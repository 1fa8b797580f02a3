"""Fixtures of the TORCS tests (marker ``torcs``, deselected by default; ``make test-torcs``).

They need Debian's ``torcs`` 1.3.7 and its source package's headers: the robot is built once per
session into a temporary local TORCS dir, from $TORCS_SRC or `apt-get source torcs` run there.
Where TORCS is missing they fail with what to install: `make test-torcs` (and CI's TORCS step)
decide beforehand whether TORCS can be had, and say SKIPPED there when it cannot.
"""

from __future__ import annotations

import pytest

from comfort_irl.torcs.install import build_robot


@pytest.fixture(scope="session")
def torcs_install(tmp_path_factory: pytest.TempPathFactory):
    return build_robot(tmp_path_factory.mktemp("torcs"))
