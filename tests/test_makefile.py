"""``make clean`` removes generated files only: nothing it deletes is tracked by git (the committed report's
figures among them)."""

import glob
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _clean_targets() -> list[str]:
    """The paths the clean recipe's ``rm -rf`` lines name, as make would run them (dry run)."""
    recipe = subprocess.run(["make", "-n", "clean"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    targets = []
    for line in recipe.replace("\\\n", " ").splitlines():  # continued lines joined
        words = shlex.split(line)
        if words[:2] == ["rm", "-rf"]:
            targets += words[2:]
    return targets


@pytest.mark.skipif(shutil.which("make") is None or not (ROOT / ".git").exists(), reason="needs make and git")
def test_make_clean_deletes_no_tracked_file():
    tracked = set(subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                                 check=True).stdout.splitlines())
    targets = _clean_targets()
    assert targets, "the clean recipe names no rm -rf target"
    doomed = set()
    for pattern in targets:
        for hit in glob.glob(str(ROOT / pattern)):
            path = Path(hit)
            files = [path] if path.is_file() else [f for f in path.rglob("*") if f.is_file()]
            doomed |= {str(f.relative_to(ROOT)) for f in files}
        # a folder not present now still must not hold tracked files
        doomed |= {t for t in tracked if t == pattern or t.startswith(pattern.rstrip("/") + "/")}
    assert not doomed & tracked, sorted(doomed & tracked)[:10]
