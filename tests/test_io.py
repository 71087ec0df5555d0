"""pmmd.io: files appear whole or not at all, temporary files never stay, and no writer rolls its own."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pmmd import io


class Boom(Exception):
    pass


class Unpicklable:
    def __reduce__(self):
        raise Boom


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture
def fsyncs(monkeypatch):
    """Paths fsync'd (by /proc/self/fd), in order."""
    seen: list[str] = []
    real = os.fsync

    def spy(fd):
        seen.append(os.readlink(f"/proc/self/fd/{fd}"))
        return real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    return seen


def test_temp_names_are_hidden_beside_the_target_unique_and_name_their_process(tmp_path):
    a, b = io.temp_path(tmp_path / "x.json"), io.temp_path(tmp_path / "x.json")
    assert a != b and a.parent == b.parent == tmp_path
    assert a.name.startswith(".x.json.") and a.name.endswith(io.TEMP_SUFFIX)
    assert io.temp_pid(a.name, "x.json") == os.getpid()
    assert io.temp_pid(a.name, "y.json") is None
    assert io.temp_pid(".x.json.other-host-7.0123abcd.tmp", "x.json") is None  # another host: not ours to judge
    assert io.temp_pid("x.json", "x.json") is None


@pytest.mark.parametrize("write", [
    lambda p: io.write_bytes(p, b"new"),
    lambda p: io.write_text(p, "new"),
    lambda p: io.write_json(p, {"a": 1}),
    lambda p: io.torch_save({"a": 1}, p),
], ids=["bytes", "text", "json", "torch"])
def test_writers_publish_a_complete_file_fsync_it_and_its_folder(tmp_path, fsyncs, write):
    target = tmp_path / "f"
    assert write(target) == target
    assert _names(tmp_path) == ["f"]
    tmps = [p for p in fsyncs if Path(p).name.startswith(".f.")]
    assert tmps and str(tmp_path) in fsyncs and fsyncs.index(str(tmp_path)) > fsyncs.index(tmps[-1])


def test_an_existing_file_is_replaced_atomically_never_missing(tmp_path, monkeypatch):
    target = tmp_path / "f"
    target.write_text("old")
    seen, unlinked = [], []
    real_replace, real_unlink = os.replace, os.unlink

    def replace(src, dst):
        seen.append(target.read_text())  # the old file is still there when the new one takes its name
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(os, "unlink", lambda p, *a, **k: (unlinked.append(Path(p)), real_unlink(p, *a, **k)))
    io.write_text(target, "new")
    assert seen == ["old"] and target not in unlinked
    assert target.read_text() == "new" and _names(tmp_path) == ["f"]


def test_a_failing_writer_leaves_no_partial_file_and_no_temporary_file(tmp_path):
    target = tmp_path / "f"
    with pytest.raises(Boom):
        with io.atomic_open(target, "w") as f:
            f.write("half")
            raise Boom
    assert _names(tmp_path) == []
    target.write_text("old")
    with pytest.raises(Boom):
        with io.atomic_path(target) as tmp:
            tmp.write_text("half")
            raise Boom
    with pytest.raises(TypeError):
        io.write_json(target, {"a": object()})
    with pytest.raises(Boom):
        io.torch_save({"ok": 1, "bad": Unpicklable()}, target)
    assert _names(tmp_path) == ["f"] and target.read_text() == "old"


def test_a_full_disk_leaves_no_temporary_file(tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError) as e:
        io.write_bytes(tmp_path / "f", b"x")
    assert io.is_disk_full(e.value) and _names(tmp_path) == []


@pytest.mark.parametrize("links", [True, False], ids=["hard links", "no hard links"])
def test_publish_new_refuses_an_existing_file_and_keeps_it(tmp_path, monkeypatch, links):
    """A hard link fails atomically on an existing name; without hard links a checked rename refuses it too."""
    def no_link(src, dst, *a, **k):
        raise OSError(errno.EPERM, "Operation not permitted", str(dst))

    if not links:
        monkeypatch.setattr(os, "link", no_link)
    target = tmp_path / "f"
    io.write_text(target, "first", replace=False)
    with pytest.raises(FileExistsError):
        io.write_text(target, "second", replace=False)
    assert target.read_text() == "first" and _names(tmp_path) == ["f"]


def test_publish_link_replaces_by_a_link_or_a_copy_never_leaving_a_gap(tmp_path, monkeypatch):
    a, b, final = tmp_path / "a", tmp_path / "b", tmp_path / "final"
    a.write_text("A")
    b.write_text("B")
    io.publish_link(a, final)
    assert os.path.samefile(a, final)
    real = os.replace
    seen = []
    monkeypatch.setattr(os, "replace", lambda s, d: (seen.append(final.read_text()), real(s, d)))
    io.publish_link(b, final)
    assert seen == ["A"] and os.path.samefile(b, final) and a.read_text() == "A"
    io.publish_link(b, final)  # already that file (a resumed run ending again): no temporary file stays
    assert os.path.samefile(b, final) and _names(tmp_path) == ["a", "b", "final"]
    monkeypatch.setattr(os, "link", lambda *a, **k: (_ for _ in ()).throw(OSError(errno.EPERM, "no links")))
    io.publish_link(a, final)
    assert final.read_text() == "A" and not os.path.samefile(a, final)
    assert _names(tmp_path) == ["a", "b", "final"]


def test_torch_save_round_trips(tmp_path):
    torch = pytest.importorskip("torch")
    obj = {"w": torch.arange(6.0).reshape(2, 3), "step": 7, "names": ["a", "b"]}
    io.torch_save(obj, tmp_path / "c.pt")
    back = torch.load(tmp_path / "c.pt", weights_only=True)
    assert torch.equal(back["w"], obj["w"]) and back["step"] == 7 and back["names"] == ["a", "b"]


def test_write_json_is_json_dumps_plus_end(tmp_path):
    obj = {"b": [1, 2.5], "a": None}
    io.write_json(tmp_path / "a.json", obj, indent=2, sort_keys=True)
    io.write_json(tmp_path / "b.json", obj, end="")
    assert (tmp_path / "a.json").read_text() == json.dumps(obj, indent=2, sort_keys=True) + "\n"
    assert (tmp_path / "b.json").read_text() == json.dumps(obj)


def test_a_folder_is_published_whole_or_not_at_all(tmp_path, fsyncs):
    d = tmp_path / "d"
    with io.atomic_folder(d) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".d.")
        (tmp / "sub").mkdir()
        (tmp / "sub" / "x").write_text("x")
    assert _names(tmp_path) == ["d"] and (d / "sub" / "x").read_text() == "x"
    assert any(p.endswith("/sub/x") for p in fsyncs) and str(tmp_path) in fsyncs
    with pytest.raises(Boom):
        with io.atomic_folder(tmp_path / "e") as tmp:
            (tmp / "x").write_text("half")
            raise Boom
    with pytest.raises(FileExistsError):
        with io.atomic_folder(d) as tmp:
            (tmp / "y").write_text("other")
    assert _names(tmp_path) == ["d"] and _names(d) == ["sub"]


def test_sha256_matches_hashlib_and_the_cache_sees_a_changed_file(tmp_path):
    p = tmp_path / "f"
    data = os.urandom(3 * (1 << 20) + 17)
    p.write_bytes(data)
    assert io.sha256_file(p) == io.sha256_file(p, bufsize=4096) == hashlib.sha256(data).hexdigest()
    assert io.sha256_cached(p) == hashlib.sha256(data).hexdigest()
    p.write_bytes(b"other")
    assert io.sha256_cached(p) == hashlib.sha256(b"other").hexdigest()


def test_importing_pmmd_io_imports_no_heavy_module():
    code = "import sys, pmmd.io; print(sorted(m for m in ('torch', 'numpy', 'h5py') if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "[]", r.stderr


# Publishing by hand (a rename, a link, a temporary name) belongs in pmmd/io.py; shard names in pmmd/shards/files.py.
HAND_ROLLED = re.compile(r"os\.(replace|rename|link)\(|\.rename\(|\.tmp\b|\btempfile\b|mkstemp")
ALLOWED = {"io.py", "shards/files.py"}


def test_no_writer_outside_pmmd_io_publishes_by_hand():
    root = Path(__file__).resolve().parents[1] / "pmmd"
    found = [f"{p.relative_to(root)}:{k}: {line.strip()}"
             for p in sorted(root.rglob("*.py")) if p.relative_to(root).as_posix() not in ALLOWED
             for k, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if HAND_ROLLED.search(line)]
    assert not found, "write files with pmmd.io instead:\n" + "\n".join(found)
