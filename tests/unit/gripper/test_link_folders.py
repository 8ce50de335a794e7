"""The gripper emulator's pty-link folders: a killed process's are removed by the next one."""

from __future__ import annotations

import os
import subprocess
import sys

from harvestbot.sim.gripper_fw import LINK_FOLDER_PREFIX, remove_stale_link_folders


def test_folders_of_dead_processes_are_removed_and_live_ones_kept(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    stale = tmp_path / f"{LINK_FOLDER_PREFIX}{int(dead.stdout)}-abc"
    live = tmp_path / f"{LINK_FOLDER_PREFIX}{os.getpid()}-def"
    other = tmp_path / f"{LINK_FOLDER_PREFIX}notapid"
    for folder in (stale, live, other):
        folder.mkdir()
        (folder / "ttyGRIPPER").symlink_to("/dev/null")
    assert remove_stale_link_folders(str(tmp_path)) == [stale]
    assert not stale.exists() and live.exists() and other.exists()
