"""The step store (study.experiments.step_store): what its key covers, that a stored step comes back
byte for byte and is refused when it was tampered with, and that no computing step reads the report's code
(the key leaves ``study/report/`` out)."""

from __future__ import annotations

import ast
import gzip
import inspect
import json
from pathlib import Path

import pytest

from study import cli
from study.errors import StudyError
from study.experiments import step_store as ss
from study.paths import ROOT


def _tree(root: Path) -> Path:
    for name, text in {"study/a.py": "x = 1\n", "study/report/b.py": "y = 2\n", "study/README.md": "words\n",
                       "models/robot.toml": "R = 0.1\n"}.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return root


def test_the_key_covers_the_studys_code_and_inputs_but_not_the_reports(tmp_path):
    root = _tree(tmp_path)
    key = ss.step_key("paper", {"robot": 1}, root)
    assert ss.step_key("paper", {"robot": 1}, root) == key  # deterministic
    assert ss.step_key("paper", {"robot": 2}, root) != key  # inputs
    assert ss.step_key("forward", {"robot": 1}, root) != key  # the step
    for edited, changes in (("study/report/b.py", False), ("study/README.md", False), ("study/a.py", True),
                            ("models/robot.toml", True)):
        before = (root / edited).read_text()
        (root / edited).write_text(before + "# edited\n")
        assert (ss.step_key("paper", {"robot": 1}, root) != key) == changes, edited
        (root / edited).write_text(before)
    (root / "study" / "new.py").write_text("")  # a new source file is a new input too
    assert ss.step_key("paper", {"robot": 1}, root) != key


def _compute(calls: list, content: bytes = b"t,x\n0,1\n"):
    def compute(folder: Path) -> Path:
        calls.append(folder)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "table.csv").write_bytes(content)
        (folder / "manifest.json").write_text('{"kind": "toy"}\n')
        return folder
    return compute


def test_a_stored_step_comes_back_byte_for_byte_and_a_refresh_recomputes(tmp_path):
    store, out, calls = ss.StepStore(tmp_path / "store"), tmp_path / "results" / "toy", []
    computed = ss.run_step(store, "toy", {"n": 1}, out, _compute(calls))  # computed and kept
    assert not computed.taken and computed.note is None
    assert len(calls) == 1 and calls[0] != out  # in a temporary folder, not in place
    assert computed.value == calls[0]  # what the computation returned (here the folder it wrote)
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "table.csv"]
    assert ss.taken_note(out) is None
    record = json.loads((store.folder("toy") / ss.RECORD).read_text())
    assert set(record["files"]) == {"manifest.json", "table.csv"}
    assert gzip.decompress((store.folder("toy") / "table.csv.gz").read_bytes()) == b"t,x\n0,1\n"

    (out / "table.csv").unlink()
    taken = ss.run_step(store, "toy", {"n": 1}, out, _compute(calls))
    assert taken.taken and taken.value is None
    assert len(calls) == 1 and taken.note["key"] == record["key"]  # taken, not computed
    assert (out / "table.csv").read_bytes() == b"t,x\n0,1\n" and ss.taken_note(out)["step"] == "toy"

    assert not ss.run_step(store, "toy", {"n": 2}, out, _compute(calls, b"t,x\n0,2\n")).taken  # other inputs
    assert len(calls) == 2 and (out / "table.csv").read_bytes() == b"t,x\n0,2\n" and ss.taken_note(out) is None
    assert not ss.run_step(store, "toy", {"n": 2}, out, _compute(calls), refresh=True).taken
    assert len(calls) == 3
    assert not [p for p in store.root.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_a_tampered_store_is_refused_in_one_line_and_nothing_is_written(tmp_path):
    store, out, calls = ss.StepStore(tmp_path / "store"), tmp_path / "toy", []
    ss.run_step(store, "toy", {}, out, _compute(calls))
    packed = store.folder("toy") / "table.csv.gz"
    packed.write_bytes(gzip.compress(b"t,x\n0,9\n", mtime=0))  # same size, other bytes
    (out / "table.csv").write_bytes(b"mine\n")
    with pytest.raises(StudyError, match="does not match its record"):
        ss.run_step(store, "toy", {}, out, _compute(calls))
    assert (out / "table.csv").read_bytes() == b"mine\n" and len(calls) == 1
    # a member that inflates past the size its record states is refused without inflating it all
    packed.write_bytes(gzip.compress(b"0" * 10**6, mtime=0))
    with pytest.raises(StudyError, match="does not match its record"):
        ss.run_step(store, "toy", {}, out, _compute(calls))
    record = json.loads((store.folder("toy") / ss.RECORD).read_text())
    for files in ({}, {"table.csv": {"bytes": "many"}}, {"../x": {"bytes": 1, "sha256": ""}}, ["table.csv"]):
        (store.folder("toy") / ss.RECORD).write_text(json.dumps({**record, "files": files}))
        with pytest.raises(StudyError, match="lists no valid files"):
            ss.run_step(store, "toy", {}, out, _compute(calls))
    (store.folder("toy") / ss.RECORD).write_text("{not json")
    with pytest.raises(StudyError, match="is not JSON"):
        ss.run_step(store, "toy", {}, out, _compute(calls))


def test_refresh_store_needs_a_store(capsys):
    assert cli.main(["convergence", "--refresh-store"]) == cli.EXIT_ERROR
    assert capsys.readouterr().err.strip() == "error: --refresh-store needs --store DIR"


def _imports(source: str) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_no_computing_step_imports_the_reports_code():
    # the key leaves study/report/ out: that is sound only while no step can run its code
    for path in sorted((ROOT / "study").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel.startswith("study/report/") or rel == "study/cli.py":
            continue
        assert not {m for m in _imports(path.read_text()) if m.startswith("study.report")}, rel
    for command in (cli.cmd_paper, cli.cmd_convergence, cli.cmd_forward, cli.cmd_design, cli.cmd_maps,
                    cli._step_store, cli._taken):
        assert not {m for m in _imports(inspect.getsource(command)) if m.startswith("study.report")}


def test_every_stored_step_is_one_declaration_the_cli_the_makefile_and_the_report_follow(tmp_path):
    # STEPS is the one list: each step's command takes --store, make report passes it (and the Makefile's
    # list, whose turn report-check recomputes, is the same), and the report looks for the step's taken
    # note in the folder STEPS names
    parser = cli.build_parser()
    makefile = (ROOT / "Makefile").read_text()
    declared = [line.partition(":=")[2].split() for line in makefile.splitlines() if line.startswith("STORED_STEPS")]
    assert declared == [list(ss.STEPS)]
    for step, folder in ss.STEPS.items():
        args = parser.parse_args([step, "--store", str(tmp_path)])
        assert args.store == str(tmp_path), step
        assert any(f"$(CLI) {step} " in line and f"$(call step_store,{step})" in line
                   for line in makefile.splitlines()), step
        target = tmp_path / "results" / folder / ("d3s800" if step == "maps" else "")
        target.mkdir(parents=True, exist_ok=True)
        assert ss.step_folders(tmp_path / "results", step) == [target], step
