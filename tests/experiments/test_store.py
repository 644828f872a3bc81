"""The committed case store: a sweep that takes its cases from the store writes the same tables, byte for
byte, as one that computes them; a store that disagrees with the code fails the sweep; a store that does not
verify is not used; a case whose code changed is computed, not taken; the per-sample table is opt-in."""

import hashlib
import json

import pandas as pd
import pytest

import study.experiments.sweep as sw
from study.errors import StudyError
from study.experiments.cases import PipelineChoice, build_cases, line_paths
from study.experiments.sweep import sweep
from study.experiments.sweep.store import StoreDir, check_sample, read_store
from study.io import read_metrics

SHORT = dict(duration=0.02, dt=1e-3)
#: The paper comparison's two sides (pairs), a second subject variant, and a pipeline outside the pairs.
CHOICES = ("simplified", "simplified:solver=lu", "exudyn", "loop-closure")


def cases(plans=(0.0, 90.0)):
    return build_cases([PipelineChoice.parse(c) for c in CHOICES], line_paths(list(plans), [45.0], **SHORT))


@pytest.fixture(scope="module")
def stored(robot, tmp_path_factory):
    """A sweep that computed every case and wrote the store, and its tables' bytes."""
    root = tmp_path_factory.mktemp("store")
    first = sweep(cases(), robot, root / "computed", progress=False, store=root / "store")
    assert (first.n_run, first.n_restored) == (8, 0)
    tables = {n: (root / "computed" / n).read_bytes() for n in ("metrics.csv", "paper_comparison.csv")}
    return root, tables


def _copy(store: StoreDir, to) -> StoreDir:
    """A copy of ``store``'s files at ``to`` (the module's store stays as the sweep wrote it)."""
    copy = StoreDir(to)
    copy.root.mkdir()
    for p in (*store.tables, store.manifest):
        (copy.root / p.name).write_bytes(p.read_bytes())
    return copy


def _tamper(store: StoreDir, pipeline: str, metric: str, by: float) -> None:
    """Edit the stored metric of every case of ``pipeline`` and re-seal the manifest (a store someone edited
    on purpose, or one made by other code under the same keys: only a recomputation can tell)."""
    table = read_metrics(store.metrics)
    table.loc[table.pipeline == pipeline, metric] += by
    table.to_csv(store.metrics, index=False)
    manifest = json.loads(store.manifest.read_text())
    manifest["files"]["metrics.csv"]["sha256"] = hashlib.sha256(store.metrics.read_bytes()).hexdigest()
    store.manifest.write_text(json.dumps(manifest))


def test_cases_from_the_store_give_the_same_tables_byte_for_byte(robot, stored):
    root, tables = stored
    store = StoreDir(root / "store")
    before = {p.name: p.stat().st_mtime_ns for p in (*store.tables, store.manifest)}
    again = sweep(cases(), robot, root / "restored", progress=False, store=store.root)
    # every case from the store; one per label recomputed and compared (4 labels, 2 cases each: ceil(0.05 x 2) = 1)
    assert (again.n_run, again.n_restored, again.n_checked) == (0, 8, 4)
    for name, data in tables.items():
        assert (root / "restored" / name).read_bytes() == data, name
    manifest = json.loads((root / "restored" / "manifest.json").read_text())
    assert manifest["store"]["n_restored"] == 8 and "samples.csv.gz" not in manifest["tables"]
    # the same content: the committed files are left as they are
    assert {p.name: p.stat().st_mtime_ns for p in (*store.tables, store.manifest)} == before


def test_a_store_that_disagrees_with_the_code_fails_the_sweep_in_one_line(robot, stored, tmp_path):
    root, _ = stored
    store = _copy(StoreDir(root / "store"), tmp_path / "store")
    # 1e-6 rad/s on an exact pipeline whose declared tolerance is 1e-9: a change of numerics
    _tamper(store, "simplified", "max_abs_omega_error", 1e-6)
    with pytest.raises(StudyError) as err:
        sweep(cases(), robot, tmp_path / "out", progress=False, store=store.root)
    message = str(err.value)
    assert "\n" not in message and str(store.root) in message and "max_abs_omega_error" in message
    assert not (tmp_path / "out" / "metrics.csv").exists()  # no table from a store that lies


def test_a_store_that_does_not_verify_is_not_used_and_is_rewritten(robot, stored, tmp_path, capsys):
    root, tables = stored
    store = _copy(StoreDir(root / "store"), tmp_path / "store")
    with store.metrics.open("a") as fh:  # an edit the manifest does not vouch for
        fh.write("x\n")
    result = sweep(cases(), robot, tmp_path / "out", progress=False, store=store.root)
    assert result.n_restored == 0 and result.n_run == 8
    assert "is not used" in capsys.readouterr().err
    assert len(read_store(store)) == 8  # rewritten: it verifies again
    metrics = pd.read_csv(tmp_path / "out" / "metrics.csv").drop(columns=["us_per_sample", "setup_ms"])
    expected = pd.read_csv(pd.io.common.BytesIO(tables["metrics.csv"])).drop(columns=["us_per_sample", "setup_ms"])
    pd.testing.assert_frame_equal(metrics, expected)


def test_a_case_whose_code_changed_is_computed_not_taken(robot, stored, tmp_path, monkeypatch):
    root, _ = stored
    store = _copy(StoreDir(root / "store"), tmp_path / "store")
    real = sw.code_fingerprint
    # the loop closure's code "changed": its cases get other keys; the simplified and typical ones do not
    monkeypatch.setattr(sw, "code_fingerprint", lambda name: real(name) + ("x" if name == "loop-closure" else ""))
    result = sweep(cases(), robot, tmp_path / "out", progress=False, store=store.root)
    assert (result.n_run, result.n_restored) == (2, 6)
    assert len(read_store(store)) == 8  # rewritten with the new keys, the old ones gone
    assert set(read_metrics(store.metrics).case) == set(pd.read_csv(tmp_path / "out" / "metrics.csv").case)


def test_samples_are_opt_in_and_then_nothing_comes_from_the_store(robot, stored, tmp_path):
    root, _ = stored
    out = tmp_path / "out"
    with_samples = sweep(cases(), robot, out, progress=False, store=root / "store", samples=True)
    assert with_samples.n_restored == 0 and len(pd.read_csv(out / "samples.csv.gz")) == 8 * 21 * 3
    without = sweep(cases(), robot, out, progress=False)
    # the table of the earlier sweep is gone: nothing vouches for it now
    assert without.n_run == 0 and not (out / "samples.csv.gz").exists()


def test_check_sample_is_stratified_and_bounded():
    keys = {"a": [f"a{i}" for i in range(30)], "b": ["b0"], "c": [f"c{i}" for i in range(5)]}
    chosen = check_sample(keys, 0.1, "salt")
    # ceil(0.1 n), at least one: 3 of a, 1 of b, 1 of c
    assert sorted(k[0] for k in chosen) == ["a", "a", "a", "b", "c"]
    assert check_sample(keys, 0.1, "salt") == chosen  # deterministic for one store
    assert check_sample(keys, 0.1, "other") != chosen  # another store, another sample
    assert check_sample(keys, 0.0, "salt") == []
    assert len(check_sample(keys, 1.0, "salt")) == 36
    with pytest.raises(StudyError, match="--store-check"):
        check_sample(keys, 1.5, "salt")
