"""Output files: only a missing target or a regular file is replaced, files written together
appear together or not at all, and a failed write (a full disk) is one StudyError with nothing left."""

import errno
import os
import stat
from pathlib import Path

import pandas as pd
import pytest

from study.errors import StudyError
from study.io import atomic_path, atomic_paths, write_csv


def _no_space(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_existing_folder_is_refused_and_left_alone(tmp_path):
    (tmp_path / "x.csv").mkdir()
    with pytest.raises(StudyError, match=r"refusing to write .*x\.csv: it exists and is a folder"):
        with atomic_path(tmp_path / "x.csv") as tmp:
            tmp.write_text("a\n")
    assert [p.name for p in tmp_path.iterdir()] == ["x.csv"] and list((tmp_path / "x.csv").iterdir()) == []


def test_symlink_is_refused_not_followed_nor_replaced(tmp_path):
    real = tmp_path / "real.csv"
    real.write_text("mine\n")
    (tmp_path / "link.csv").symlink_to(real)
    with pytest.raises(StudyError, match="it exists and is a symbolic link"):
        write_csv(pd.DataFrame({"a": [1]}), tmp_path / "link.csv")
    assert (tmp_path / "link.csv").is_symlink() and real.read_text() == "mine\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.csv", "real.csv"]


def test_fifo_is_refused(tmp_path):
    os.mkfifo(tmp_path / "x.csv")
    with pytest.raises(StudyError, match="it exists and is a FIFO"):
        write_csv(pd.DataFrame({"a": [1]}), tmp_path / "x.csv")
    assert stat.S_ISFIFO(os.lstat(tmp_path / "x.csv").st_mode) and len(list(tmp_path.iterdir())) == 1


def test_device_node_is_refused_before_anything_is_written(monkeypatch):
    # Run as root, the old code made /dev/.null.*.tmp and renamed it onto /dev/null, turning the device
    # into a regular file. os.replace is disarmed here so that even that code cannot do it.
    def refuse(src, dst):
        raise AssertionError(f"would replace {dst}")

    monkeypatch.setattr(os, "replace", refuse)
    before = set(os.listdir("/dev"))
    with pytest.raises(StudyError, match="refusing to write /dev/null: it exists and is a character device"):
        with atomic_path("/dev/null") as tmp:
            tmp.write_text("x\n")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode) and set(os.listdir("/dev")) == before


def test_pair_is_checked_up_front_so_neither_file_appears(tmp_path):
    (tmp_path / "x.json").mkdir()
    (tmp_path / "x.csv").write_text("old\n")
    with pytest.raises(StudyError, match=r"x\.json: it exists and is a folder"):
        with atomic_paths(tmp_path / "x.csv", tmp_path / "x.json") as (csv_tmp, json_tmp):
            csv_tmp.write_text("new\n")
            json_tmp.write_text("{}\n")
    assert (tmp_path / "x.csv").read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.csv", "x.json"]


def test_pair_rename_failing_halfway_is_undone(tmp_path, monkeypatch):
    # The first rename succeeds, the second fails (the disk went read-only between them): the first
    # target must get its previous content back and the new second file must not exist.
    (tmp_path / "a.csv").write_text("old a\n")
    real_replace = os.replace
    calls = []

    def second_fails(src, dst):
        calls.append(Path(dst).name)
        if Path(dst).name == "b.json":
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", second_fails)
    with pytest.raises(StudyError, match=r"cannot write .*b\.json: Read-only file system"):
        with atomic_paths(tmp_path / "a.csv", tmp_path / "b.json") as (a_tmp, b_tmp):
            a_tmp.write_text("new a\n")
            b_tmp.write_text("new b\n")
    assert calls[:2] == ["a.csv", "b.json"]
    assert (tmp_path / "a.csv").read_text() == "old a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.csv"]  # no b.json, no temporary, no backup link


def test_full_disk_while_writing_is_one_error_naming_the_file_and_leaves_nothing(tmp_path, monkeypatch):
    def partial_then_full(self, path, **kwargs):
        Path(path).write_text("a\n1\n")  # part of the table reached the disk
        _no_space()

    monkeypatch.setattr(pd.DataFrame, "to_csv", partial_then_full)
    target = tmp_path / "t.csv"
    with pytest.raises(StudyError) as info:
        write_csv(pd.DataFrame({"a": [1, 2]}), target)
    assert str(info.value) == f"cannot write {target}: No space left on device"
    assert list(tmp_path.iterdir()) == []


def test_full_disk_keeps_the_previous_table(tmp_path, monkeypatch):
    target = tmp_path / "t.csv"
    write_csv(pd.DataFrame({"a": [1.5]}), target)
    monkeypatch.setattr(pd.DataFrame, "to_csv", _no_space)
    with pytest.raises(StudyError, match="No space left on device"):
        write_csv(pd.DataFrame({"a": [2.5]}), target)
    assert target.read_text() == "a\n1.5\n"
    assert [p.name for p in tmp_path.iterdir()] == ["t.csv"]


def test_gzip_and_permissions_as_before(tmp_path):
    frame = pd.DataFrame({"x": [0.1, 1 / 3], "s": ["a", "b"]})
    write_csv(frame, tmp_path / "f.csv.gz")
    with open(tmp_path / "f.csv.gz", "rb") as fh:
        assert fh.read(2) == b"\x1f\x8b"  # the gzip magic number (RFC 1952)
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "f.csv.gz"), frame)  # shortest round-trip floats
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(os.stat(tmp_path / "f.csv.gz").st_mode) == 0o666 & ~mask


def test_full_disk_on_the_second_file_of_a_pair_names_it_and_leaves_neither(tmp_path, monkeypatch):
    from study.io import dump_csv, dump_json

    monkeypatch.setattr(Path, "write_text", lambda self, text: _no_space())
    with pytest.raises(StudyError) as info:
        with atomic_paths(tmp_path / "x.csv", tmp_path / "x.json") as (csv_tmp, json_tmp):
            dump_csv(pd.DataFrame({"a": [1]}), csv_tmp)
            dump_json({"a": 1}, json_tmp)
    assert str(info.value) == f"cannot write {tmp_path / 'x.json'}: No space left on device"
    assert list(tmp_path.iterdir()) == []


def test_pair_undo_works_without_hard_links(tmp_path, monkeypatch):
    # On a file system without hard links the previous content is kept by a copy instead.
    def no_links(src, dst):
        raise OSError(errno.EPERM, os.strerror(errno.EPERM))

    monkeypatch.setattr(os, "link", no_links)
    (tmp_path / "a.csv").write_text("old a\n")
    (tmp_path / "b.json").write_text("old b\n")
    real_replace = os.replace
    monkeypatch.setattr(os, "replace", lambda src, dst: _no_space() if Path(dst).name == "b.json"
                        else real_replace(src, dst))
    with pytest.raises(StudyError, match=r"b\.json: No space left on device"):
        with atomic_paths(tmp_path / "a.csv", tmp_path / "b.json") as (a_tmp, b_tmp):
            a_tmp.write_text("new a\n")
            b_tmp.write_text("new b\n")
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == {"a.csv": "old a\n", "b.json": "old b\n"}
