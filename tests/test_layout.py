"""The layout of the package, checked from the files (after MuJoCo Menagerie's test of its model folders):
every pipeline folder is complete and registered, every robot file loads and names its source, and no
module imports a layer above its own. Adding a pipeline is one folder and one registry line; adding a robot
is one TOML file: this test says what is missing."""

import ast
import tomllib
from pathlib import Path

import pytest

from study.delta.library import load, robot_names
from study.paths import MODELS, ROOT
from study.pipelines import BUILTIN

STUDY = ROOT / "study"
PIPELINE_FOLDERS = sorted(p for p in (STUDY / "pipelines").iterdir()
                          if p.is_dir() and (p / "__init__.py").exists())

#: The layers, lowest first: a module may import its own layer and those below, never one above.
#: ``errors``, ``io``, ``paths``, ``provenance``, ``blas`` and ``memo`` are leaves: importable by all, importing none.
LAYERS = ("delta", "pipelines", "experiments", "report", "face")
LEAVES = ("errors", "io", "paths", "provenance", "blas", "memo")
FACE = ("api", "cli", "__init__", "__main__")


def _module(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts)


def _layer(module: str) -> int | None:
    """Index in LAYERS of a ``study.*`` module, -1 for a leaf, None outside the study."""
    parts = module.split(".")
    if parts[0] != "study":
        return None
    if len(parts) == 1 or parts[1] in FACE:
        return LAYERS.index("face")
    if parts[1] in LEAVES:
        return -1
    return LAYERS.index(parts[1])


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import of the file, at any depth (functions' imports too)."""
    tree = ast.parse(path.read_text(), str(path))
    package = _module(path).rsplit(".", 1)[0] if path.name != "__init__.py" else _module(path)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module
            out.append((node.lineno, module))
    return out


@pytest.mark.parametrize("folder", PIPELINE_FOLDERS, ids=lambda p: p.name)
def test_every_pipeline_folder_is_complete_and_registered(folder):
    assert (folder / "README.md").is_file(), f"{folder.name}/ has no README.md"
    face = folder / "pipeline.py"
    assert face.is_file(), f"{folder.name}/ has no pipeline.py"
    tree = ast.parse(face.read_text())
    assigned = {t.id for node in tree.body if isinstance(node, ast.Assign) for t in node.targets
                if isinstance(t, ast.Name)}
    assert "SPEC" in assigned, f"{folder.name}/pipeline.py does not export SPEC"
    module = f"study.pipelines.{folder.name}.pipeline"
    assert module in BUILTIN.values(), f"{module} has no entry in study.pipelines.BUILTIN"


def test_every_registry_entry_has_its_module():
    for name, module in BUILTIN.items():
        path = ROOT / Path(*module.split(".")).with_suffix(".py")
        assert path.is_file(), f"pipeline {name!r}: no file {path.relative_to(ROOT)}"


@pytest.mark.parametrize("name", robot_names())
def test_every_robot_file_loads_and_names_its_source(name):
    document = tomllib.loads((MODELS / f"{name}.toml").read_text())
    source = document.get("robot", {}).get("source", "")
    assert source.strip(), f"models/{name}.toml: [robot] source is missing"
    robot = load(name)
    assert robot.source == source
    if "inertia" in document:
        assert document["inertia"].get("source", "").strip(), f"models/{name}.toml: [inertia] source is missing"


def test_robot_files_are_found():
    assert {p.stem for p in MODELS.glob("*.toml")} == set(robot_names()) and "d3s800" in robot_names()


def test_no_module_imports_a_layer_above_its_own():
    upward = []
    for path in sorted(STUDY.rglob("*.py")):
        own = _layer(_module(path))
        for line, module in _imports(path):
            other = _layer(module)
            if other is None:
                continue
            if own == -1 and other != -1:
                upward.append(f"{path.relative_to(ROOT)}:{line}: the leaf imports {module}")
            elif other > own:
                upward.append(f"{path.relative_to(ROOT)}:{line}: {LAYERS[own]} imports {module} ({LAYERS[other]})")
    assert not upward, "\n".join(upward)


def test_the_layer_rule_sees_an_upward_import(tmp_path):
    # the rule can fail: a pipeline module importing the experiments is caught
    path = STUDY / "pipelines" / "x.py"
    assert _layer(_module(path)) == LAYERS.index("pipelines")
    assert _layer("study.experiments.compare") > _layer(_module(path))
    assert _layer("study.io") == -1 and _layer("study") == LAYERS.index("face") and _layer("numpy") is None


#: Test files of the face and the leaves stay at the top of tests/, beside the shared helpers.
TOP_LEVEL_TESTS = {"test_api.py", "test_cli.py", "test_contract.py", "test_examples.py", "test_io.py",
                   "test_layout.py", "test_makefile.py", "test_memo.py"}


def test_tests_mirror_the_packages():
    # tests/<layer>/ for delta, pipelines (tests/pipelines/<name>/ for a pipeline folder), experiments,
    # report; every other test file is one of the face's or the leaves'. Basenames are unique (pytest
    # imports test files by basename).
    tests = ROOT / "tests"
    files = sorted(tests.rglob("test_*.py"))
    assert len({f.name for f in files}) == len(files), "two test files share a basename"
    for f in files:
        folder = f.parent.relative_to(tests).parts
        if not folder:
            assert f.name in TOP_LEVEL_TESTS, f"{f.name}: put it under tests/<layer>/ (delta, pipelines, experiments, report)"
            continue
        assert folder[0] in LAYERS[:-1], f"{f.relative_to(ROOT)}: tests/{folder[0]} mirrors no layer of study/"
        assert (STUDY.joinpath(*folder)).is_dir(), f"{f.relative_to(ROOT)}: study/{'/'.join(folder)} does not exist"
