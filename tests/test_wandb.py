"""``zacl train --wandb``: the same scalars as TensorBoard in a W&B run (offline, no network),
and a one-line error without the wandb package."""

from __future__ import annotations

import glob
import json
import struct
import sys

import pytest

from zacl.cli import main

TRAIN = ["train", "biased-rps", "--algo", "selfplay", "--steps", "3000", "--set", "num_envs=100",
         "--no-progress", "--no-eval"]


def wandb_records(path: str) -> list[bytes]:
    """The records of a ``.wandb`` transaction log (LevelDB log format: 32 KiB blocks of
    chunks with a 7-byte header, after a 7-byte file header)."""
    with open(path, "rb") as f:
        data = f.read()
    assert data[:4] == b":W&B", data[:8]
    pos, block, out, part = 7, 32768, [], b""
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        chunk, pos = data[pos + 7:pos + 7 + length], pos + 7 + length
        if kind == 0:
            break
        part = chunk if kind in (1, 2) else part + chunk  # full/first, middle/last
        if kind in (1, 4):
            out.append(part)
    return out


def wandb_history(run_dir: str) -> list[dict]:
    from wandb.proto import wandb_internal_pb2 as pb

    (path,) = glob.glob(f"{run_dir}/run-*.wandb")
    rows = []
    for data in wandb_records(path):
        rec = pb.Record()
        rec.ParseFromString(data)
        if rec.WhichOneof("record_type") == "history":
            rows.append({it.key or "/".join(it.nested_key): json.loads(it.value_json)
                         for it in rec.history.item})
    return rows


def test_wandb_offline_run_holds_the_metrics(tmp_path, monkeypatch, capsys):
    pytest.importorskip("wandb")
    for var, sub in (("WANDB_DIR", "wb"), ("WANDB_CONFIG_DIR", "cfg"), ("WANDB_CACHE_DIR", "cache"),
                     ("WANDB_DATA_DIR", "data")):
        monkeypatch.setenv(var, str(tmp_path / sub))
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    out = tmp_path / "run"
    assert main([*TRAIN, "--out", str(out), "--wandb", "zacl-test"]) == 0
    (run_dir,) = glob.glob(str(tmp_path / "wb" / "wandb" / "offline-run-*"))
    history = wandb_history(run_dir)
    records = [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines()]
    assert len(history) == len(records) >= 2
    for row, rec in zip(history, records, strict=True):
        assert row["env_steps"] == rec["env_steps"]
        floats = {k: v for k, v in rec.items() if isinstance(v, float)}
        assert {"row_return", "column_return", "sps"} <= floats.keys()
        for key, val in floats.items():  # every scalar TensorBoard gets
            assert row[key] == pytest.approx(val, rel=1e-6, abs=1e-9), key


def test_wandb_missing_is_one_line_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb fails, find_spec is None
    out = tmp_path / "run"
    assert main([*TRAIN, "--out", str(out), "--wandb"]) == 2
    err = capsys.readouterr().err
    assert err == ("zacl train: error: --wandb: needs the wandb package: pip install wandb "
                   "(from a zacl checkout: pip install '.[wandb]')\n")
    assert not out.exists()


def test_wandb_missing_from_the_python_api(tmp_path, monkeypatch):
    from zacl.train import LoggerError, _writer

    monkeypatch.setitem(sys.modules, "wandb", None)
    with pytest.raises(LoggerError, match=r"pip install '\.\[wandb\]'"):
        _writer(str(tmp_path), "zacl-test")
