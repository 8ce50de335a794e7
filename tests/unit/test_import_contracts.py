"""The import-linter contracts are real: a wrong arrow in a copy of the tree breaks them."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LINT = Path(sys.executable).with_name("lint-imports")


def lint(tree: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(LINT), str(tree / "pyproject.toml"), "--no-cache"],
        cwd=tree,
        capture_output=True,
        text=True,
        check=False,
        env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"},
    )


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    if not LINT.exists():
        pytest.skip("lint-imports is not installed in this environment")
    dst = tmp_path_factory.mktemp("tree")
    for name in ("harvestbot", "web"):
        if (ROOT / name).exists():
            shutil.copytree(ROOT / name, dst / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", dst / "pyproject.toml")
    return dst


def test_contracts_hold_on_the_real_tree(tree):
    result = lint(tree)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.parametrize(
    ("module", "line", "broken"),
    [
        ("harvestbot/vision/_bad.py", "import can\n", "Pure layers import no IO library"),
        ("harvestbot/vision/_bad.py", "import harvestbot.drivers\n", "Adapters are imported only"),
        ("harvestbot/core/_bad.py", "import harvestbot.planning\n", "Layers"),
        (
            "harvestbot/control/_bad.py",
            "import harvestbot.sim.scene\n",
            "Adapters are imported only",
        ),
    ],
)
def test_a_wrong_arrow_breaks_a_contract(tree, module, line, broken):
    bad = tree / module
    bad.write_text(line)
    try:
        result = lint(tree)
    finally:
        bad.unlink()
    assert result.returncode != 0
    assert broken in result.stdout
    assert "BROKEN" in result.stdout
