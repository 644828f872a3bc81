"""Provenance of every result: package versions, git commit, date, machine.

A leaf of the package: it imports no layer. The packages a result depends on beyond ``CORE_PACKAGES`` (each
pipeline's engines) are the registry's to name (``study.pipelines.study_packages``); callers pass them."""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import platform
import subprocess

from study.paths import ROOT

#: Packages every result depends on; each pipeline declares its engines' packages in its spec.
CORE_PACKAGES = ("delta-study", "numpy", "scipy", "pandas")


def package_versions(packages) -> dict[str, str | None]:
    """Installed version of each of ``packages`` (None when it is not installed)."""
    out: dict[str, str | None] = {}
    for name in packages:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_commit() -> str | None:
    """HEAD commit of the checkout, with ``+dirty`` when the work tree differs from it."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                                check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "")


def provenance(packages) -> dict:
    """Date, git commit, Python, machine and the versions of ``packages`` (``study.pipelines.study_packages()``
    for a result of the study)."""
    return {
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "git_commit": git_commit(),
        "python": platform.python_version(),
        "machine": f"{platform.system()} {platform.machine()}",
        "packages": package_versions(packages),
    }
