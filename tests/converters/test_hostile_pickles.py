"""Every pickle kind pmmd reads refuses a payload that would run code.

Each payload, if unpickled by plain ``pickle`` / ``pandas.read_pickle``, creates a marker file (``os.system`` or
``builtins.open``); the marker must never appear and the error is one line naming the file.
"""

from __future__ import annotations

import builtins
import collections
import io
import os
import pickle
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pmmd.body import BodyModelError, load_body_model, standin_dir
from pmmd.body.safe_pickle import dataframe_allow_list, load_file
from pmmd.converters.agora import command as agora
from pmmd.converters.agora import reader as F
from pmmd.converters.pw3d.reader import Pw3dFormatError, load_sequence

OLD_DF = Path(__file__).resolve().parents[1] / "fixtures" / "agora-like-dataframe-pandas-1.5.3.pkl"  # tests/fixtures/README.md


class _System:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


class _Open:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (builtins.open, (str(self.marker), "w"))


def _payloads(marker: Path, wrap=lambda evil: evil) -> dict[str, bytes]:
    return {"system": pickle.dumps(wrap(_System(marker)), protocol=2),
            "open": pickle.dumps(wrap(_Open(marker)), protocol=4)}


def _one_line_naming(message: str, path: Path) -> None:
    assert str(path) in message and "\n" not in message.strip(), message


def _main_err(capsys, main, argv: list[str]) -> tuple[int, str]:
    rc = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def test_hostile_agora_dataframe_never_runs(tmp_path, capsys):
    from pmmd.cli.prepare import main

    marker = tmp_path / "pwned"
    frame = lambda evil: pd.DataFrame({"imgPath": ["a.png"], "X": [[evil]]})  # noqa: E731
    cases = {**_payloads(marker), **{f"in_cell_{k}": v for k, v in _payloads(marker, frame).items()}}
    for name, data in cases.items():
        root = tmp_path / name
        p = root / "camera_dataframe_smpl" / "train_0_withjv.pkl"
        p.parent.mkdir(parents=True)
        p.write_bytes(data)
        rc, err = _main_err(capsys, main, ["agora", "--root", str(root), "--smpl-dir", str(standin_dir()),
                                           "--out", str(tmp_path / f"out_{name}"), "--no-progress"])
        assert rc != 0 and "refusing global" in err, (name, err)
        _one_line_naming(err, p)
        assert not marker.exists(), name


def test_old_pandas_dataframe_still_reads_through_the_allow_list():
    df = load_file(OLD_DF, dataframe_allow_list())
    ref = pd.read_pickle(OLD_DF)
    assert pickle.dumps(df) == pickle.dumps(ref)
    np.testing.assert_array_equal(df.at[0, "gt_joints_2d"][1], ref.at[0, "gt_joints_2d"][1])
    assert agora.read_dataframe(str(OLD_DF)).shape == (2, 20)


def test_hostile_fit_pickle_never_runs(tmp_path):
    marker = tmp_path / "pwned"
    fit = lambda evil: {"root_pose": evil, "body_pose": np.zeros(69), "betas": np.zeros(10),  # noqa: E731
                        "translation": np.zeros(3)}
    for name, data in _payloads(marker, fit).items():
        p = tmp_path / f"{name}.pkl"
        p.write_bytes(data)
        with pytest.raises(F.FitError) as e:
            F.load_fit(p)
        assert e.value.reason == "unreadable_fit" and "refusing global" in str(e.value)
        _one_line_naming(str(e.value), p)
    assert not marker.exists()


def test_hostile_3dpw_sequence_never_runs(tmp_path, capsys):
    from pmmd.cli.prepare import main

    marker = tmp_path / "pwned"
    seq = lambda evil: {"sequence": "x", "genders": ["m"], "poses": [evil]}  # noqa: E731
    for name, data in {**_payloads(marker), **_payloads(marker, seq)}.items():
        root = tmp_path / name
        p = root / "sequenceFiles" / "test" / "evil_00.pkl"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
        with pytest.raises(Pw3dFormatError, match="refusing global") as e:
            load_sequence(p)
        _one_line_naming(str(e.value), p)
        rc, err = _main_err(capsys, main, ["3dpw", "--root", str(root), "--split", "test",
                                           "--out", str(tmp_path / f"out_{name}"), "--no-progress"])
        assert rc != 0 and "refusing global" in err
        _one_line_naming(err, p)
    assert not marker.exists()


def test_hostile_smpl_model_never_runs(tmp_path, capsys):
    from pmmd.cli.smpl import main

    marker = tmp_path / "pwned"
    model = lambda evil: {"v_template": evil, "f": np.zeros((1, 3))}  # noqa: E731
    for name, data in _payloads(marker, model).items():
        d = tmp_path / name
        d.mkdir()
        (d / "SMPL_NEUTRAL.pkl").write_bytes(data)
        with pytest.raises(BodyModelError, match="refusing global") as e:
            load_body_model(d)
        _one_line_naming(str(e.value), d / "SMPL_NEUTRAL.pkl")
        rc, err = _main_err(capsys, main, ["convert", "--smpl-dir", str(d), "--out", str(tmp_path / f"o_{name}")])
        assert rc != 0 and "refusing global" in err and str(d / "SMPL_NEUTRAL.pkl") in err
    assert not marker.exists()


def test_hostile_kid_template_never_runs(tmp_path):
    marker = tmp_path / "pwned"
    cases = dict(_payloads(marker))
    obj = np.empty(1, dtype=object)
    obj[0] = _System(marker)
    np.save(tmp_path / "object.npy", obj, allow_pickle=True)  # a .npy whose object array is a pickle
    cases["object_npy"] = (tmp_path / "object.npy").read_bytes()
    for name, data in cases.items():
        p = tmp_path / name / "smpl_kid_template.npy"
        p.parent.mkdir()
        p.write_bytes(data)
        with pytest.raises(BodyModelError) as e:
            load_body_model(standin_dir(), "neutral", kid_template=p)
        _one_line_naming(str(e.value), p)
    assert not marker.exists()


def test_pickled_kid_template_of_plain_numbers_loads(tmp_path, standin_model):
    tpl = np.load(standin_dir() / "smpl_kid_template.npy")
    p = tmp_path / "smpl_kid_template.pkl"
    p.write_bytes(pickle.dumps(tpl, protocol=2))
    bm = load_body_model(standin_dir(), "neutral", kid_template=p)
    betas = np.zeros((1, 11))
    betas[0, 10] = 1.0
    z = np.zeros((1, 3))
    np.testing.assert_array_equal(bm(betas, z, np.zeros((1, 69)), z)["vertices"].numpy(),
                                  standin_model(betas, z, np.zeros((1, 69)), z)["vertices"].numpy())


def test_no_reader_bypasses_the_restricted_unpickler():
    """Any pickle a (future) converter opens must go through pmmd.body.safe_pickle: no plain pickle / pandas /
    torch / numpy loader that can run code anywhere else in the package."""
    import re

    pkg = Path(__file__).resolve().parents[2] / "pmmd"
    banned = re.compile(r"pickle\.loads?\(|read_pickle\(|\.Unpickler\(|allow_pickle\s*=\s*True|torch\.load\((?![^)]*weights_only=True)")
    hits = [f"{p.relative_to(pkg)}:{i}: {line.strip()}" for p in sorted(pkg.rglob("*.py"))
            if p.name != "safe_pickle.py"
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if banned.search(line)]
    assert hits == []


# ---------------------------------------------------------------- AGORA fit tensors read without torch
def _tensors_equal(got: dict, ref: dict) -> None:
    for k, t in ref.items():
        want = t.detach().numpy()
        assert got[k].dtype == want.dtype and got[k].shape == want.shape and got[k].tobytes() == want.tobytes(), k


def test_fit_tensors_read_into_numpy_bit_for_bit_as_torch(agora_sample, tmp_path):
    import torch

    from pmmd.body.safe_pickle import fit_allow_list, restricted_load

    files = sorted((agora_sample / "agora_sample_data" / "smpl_gt").rglob("*.pkl"))
    assert len(files) > 40
    for p in files:
        data = p.read_bytes()
        _tensors_equal(restricted_load(data, fit_allow_list()), pickle.loads(data))  # pickle.loads: torch.load
    x = torch.randn(4, 6, dtype=torch.float64)
    odd = {"transposed": x.t(), "view": x[1, 2:5], "param": torch.nn.Parameter(torch.randn(2, 3)),
           "half": torch.randn(3).half(), "long": torch.arange(5), "scalar": torch.tensor(3.5),
           "empty": torch.zeros(0, 3)}
    data = pickle.dumps(odd)
    _tensors_equal(restricted_load(data, fit_allow_list()), pickle.loads(data))


def test_fit_pickle_is_read_without_importing_torch(agora_sample):
    import subprocess
    import sys

    p = next((agora_sample / "agora_sample_data" / "smpl_gt").rglob("*.pkl"))
    code = ("import sys; from pmmd.converters.agora import reader; f = reader.load_fit(sys.argv[1]); "
            "assert f['body_pose'].shape == (69,); print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(p)], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


class _Storage:
    """Pickles as torch.storage._load_from_bytes(data) without torch: a crafted storage payload."""

    def __init__(self, data: bytes) -> None:
        self.data = data

    def __reduce__(self):
        import torch.storage

        return (torch.storage._load_from_bytes, (self.data,))


def _storage_bytes(numel: int = 3, count: int | None = None, payload: bytes | None = None, kind: str = "FloatStorage",
                   evil=None) -> bytes:
    """A legacy torch.save of one storage, as torch writes it, with optional defects."""
    import torch

    head = b"".join(pickle.dumps(v, protocol=2) for v in (0x1950A86A20F9469CFC6C, 1001, {"little_endian": True}))
    buf = io.BytesIO()
    pk = pickle._Pickler(buf, protocol=2)  # the storage as a persistent id, as torch's legacy save writes it
    pk.persistent_id = lambda obj: ("storage", getattr(torch, kind), "k0", "cuda:0", numel, None) \
        if obj is _MARK else None
    pk.dump(evil if evil is not None else _MARK)
    body = buf.getvalue() + pickle.dumps(["k0"], protocol=2)
    raw = payload if payload is not None else np.arange(numel, dtype=np.float32).tobytes()
    return head + body + int(numel if count is None else count).to_bytes(8, "little") + raw


_MARK = object()


def _fit_with(tensor_reduce) -> bytes:
    class T:
        def __reduce__(self):
            return tensor_reduce

    return pickle.dumps({"root_pose": T(), "body_pose": np.zeros(69), "betas": np.zeros(10),
                         "translation": np.zeros(3)})


def test_crafted_fit_tensors_are_refused(tmp_path):
    import torch._utils

    from pmmd.body.safe_pickle import fit_allow_list, restricted_load

    rebuild = torch._utils._rebuild_tensor_v2
    good = _fit_with((rebuild, (_Storage(_storage_bytes()), 0, (3,), (1,), False, collections.OrderedDict())))
    np.testing.assert_array_equal(restricted_load(good, fit_allow_list())["root_pose"], [0, 1, 2])
    marker = tmp_path / "pwned"
    cases = {
        "stride_out_of_storage": (rebuild, (_Storage(_storage_bytes()), 0, (3,), (2,), False, None)),
        "offset_out_of_storage": (rebuild, (_Storage(_storage_bytes()), 1, (3,), (1,), False, None)),
        "negative_stride": (rebuild, (_Storage(_storage_bytes()), 2, (3,), (-1,), False, None)),
        "truncated_data": (rebuild, (_Storage(_storage_bytes(payload=b"\0" * 8)), 0, (3,), (1,), False, None)),
        "count_mismatch": (rebuild, (_Storage(_storage_bytes(count=2)), 0, (2,), (1,), False, None)),
        "not_a_storage_type": (rebuild, (_Storage(_storage_bytes(kind="Tensor")), 0, (3,), (1,), False, None)),
        "hostile_inside_storage": (rebuild, (_Storage(_storage_bytes(evil=_System(marker))), 0, (3,), (1,), False,
                                             None)),
    }
    for name, reduce in cases.items():
        p = tmp_path / f"{name}.pkl"
        p.write_bytes(_fit_with(reduce))
        with pytest.raises(F.FitError) as e:
            F.load_fit(p)
        assert e.value.reason == "unreadable_fit", name
        _one_line_naming(str(e.value), p)
    assert not marker.exists()
