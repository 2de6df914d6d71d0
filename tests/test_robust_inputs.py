"""Bad inputs give one clear error naming what is wrong, never a traceback from deep inside
and never a silent wrong result: ``--set`` values (validate), a hand-edited config.json
(TrainConfig.from_dict) and damaged or foreign checkpoint files (checkpoint.load/save).

All fast: no training; checkpoints are small trees built by hand.
"""

import dataclasses
import errno
import json
import os
import pickle

import numpy as np
import pytest

from zacl import checkpoint
from zacl.checkpoint import CheckpointError, CheckpointWriteError
from zacl.config import ConfigError, TrainConfig, apply_overrides, validate

# ---- validate: --set values -------------------------------------------------------------


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "NaN"])
def test_env_value_that_is_not_finite_is_refused_naming_it(text):
    cfg = apply_overrides(TrainConfig(), [f"env.arena_size={text}"])
    with pytest.raises(ConfigError) as e:
        validate(cfg)
    assert e.value.option == "--set env.arena_size"
    assert str(e.value) == f"--set env.arena_size: must be a finite number, got {float(text)}"


@pytest.mark.parametrize("value", [[1.0, float("nan")], (2, [3.0, float("inf")]),
                                   [[float("-inf")]]])
def test_env_value_nested_lists_are_checked_element_by_element(value):
    cfg = TrainConfig(env_kwargs={"sizes": value})
    with pytest.raises(ConfigError, match="finite numbers only") as e:
        validate(cfg)
    assert e.value.option == "--set env.sizes"


def test_env_values_that_are_finite_bools_or_text_pass():
    validate(TrainConfig(env_kwargs={"arena_size": 1.5, "num_prey": 3, "hard_boundary": True,
                                     "mode": "nan-free", "sizes": [1, [2.5, 3]],
                                     "big": 10 ** 30}))


def test_float_field_that_is_not_finite_is_named():
    with pytest.raises(ConfigError) as e:
        validate(apply_overrides(TrainConfig(), ["p_exp=nan"]))
    assert e.value.option == "--set p_exp" and "finite" in str(e.value)


@pytest.mark.parametrize("sets, option", [
    (["gae_lambda=-0.5"], "--set gae_lambda"),
    (["gae_lambda=1.5"], "--set gae_lambda"),
    (["gamma=1.5"], "--set gamma"),
    (["gamma=-0.1"], "--set gamma"),
    (["embed=0"], "--set embed"),
    (["heads=0"], "--set heads"),
    (["embed=10", "heads=4"], "--set heads"),
    (["attn_blocks=-1"], "--set attn_blocks"),
    (["ensemble=-1"], "--set ensemble"),
    (["rollout_len=-1"], "--set rollout_len"),
])
def test_each_bad_value_is_reported_under_its_own_option(sets, option):
    with pytest.raises(ConfigError) as e:
        validate(apply_overrides(TrainConfig(), sets))
    assert e.value.option == option
    assert str(e.value).startswith(f"{option}: ") and "\n" not in str(e.value)


def test_negative_ensemble_message_gives_the_real_bound():
    with pytest.raises(ConfigError, match=r"must be >= 0 \(0 = by algo\), got -1"):
        validate(apply_overrides(TrainConfig(), ["ensemble=-1"]))


# ---- TrainConfig.from_dict: config.json ---------------------------------------------------


def _json_round_trip(cfg: TrainConfig) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


@pytest.mark.parametrize("cfg", [
    TrainConfig(),
    TrainConfig(algo="mappo", hidden=(32,), curriculum=True, ensemble=3, lr=1e-3,
                env_kwargs={"arena_size": 1.0, "valid_spawns": False}),
    TrainConfig(network="attention", hidden=(256,), curriculum=False).resolved(),
])
def test_config_json_written_by_this_version_loads_unchanged(cfg):
    assert TrainConfig.from_dict(_json_round_trip(cfg)) == cfg


def test_config_json_of_an_older_version_loads_with_legacy_defaults():
    d = _json_round_trip(TrainConfig())
    del d["ensemble_targets"], d["network"]  # keys older versions did not write
    cfg = TrainConfig.from_dict(d)
    assert cfg.ensemble_targets == "shared" and cfg.network == "mlp"
    assert TrainConfig.from_dict({}).ensemble_targets == "shared"


def test_config_json_ints_are_numbers_and_lists_are_tuples():
    cfg = TrainConfig.from_dict({"lr": 1, "gamma": 1, "hidden": [8, 8]})
    assert cfg.lr == 1.0 and isinstance(cfg.lr, float) and isinstance(cfg.gamma, float)
    assert cfg.hidden == (8, 8)


@pytest.mark.parametrize("key, value, expected", [
    ("lr", "abc", "a finite number"),
    ("lr", None, "a finite number"),
    ("lr", float("nan"), "a finite number"),
    ("lr", True, "a finite number"),
    ("hidden", "x", "a list of integers"),
    ("hidden", [64, "a"], "a list of integers"),
    ("hidden", [64.5], "a list of integers"),
    ("num_envs", 2.5, "an integer"),
    ("num_envs", "100", "an integer"),
    ("num_envs", True, "an integer"),
    ("adv_norm", "yes", "true or false"),
    ("curriculum", 1, "true or false or null"),
    ("env", 3, "a string"),
    ("env_kwargs", [1, 2], "an object"),
])
def test_config_json_value_of_wrong_type_names_the_key(key, value, expected):
    with pytest.raises(ConfigError) as e:
        TrainConfig.from_dict({**_json_round_trip(TrainConfig()), key: value})
    assert e.value.option == f"config.json: {key}"
    assert f"expected {expected}" in str(e.value) and "\n" not in str(e.value)


def test_config_json_curriculum_may_be_null():
    assert TrainConfig.from_dict({"curriculum": None}).curriculum is None


def test_config_json_unknown_key_is_refused_as_before():
    with pytest.raises(TypeError, match="bogus"):
        TrainConfig.from_dict({"bogus": 1})


def test_config_json_that_is_not_an_object_is_refused():
    with pytest.raises(ConfigError, match="config.json"):
        TrainConfig.from_dict([1, 2])


# ---- checkpoint.load: damaged and foreign files ------------------------------------------

TREE = {"a": np.arange(64, dtype=np.float32) * 1.5 + 7, "b": {"c": np.ones((2, 3), np.int32)}}
META = {"iteration": 3}


@pytest.fixture
def saved(tmp_path):
    path = str(tmp_path / "checkpoint.npz")
    checkpoint.save(path, TREE, META)
    return path


def _refused(path, template=TREE) -> str:
    """The message of the CheckpointError that loading ``path`` raises (checked to be one
    line naming the file, without numpy's allow_pickle advice)."""
    with pytest.raises(CheckpointError) as e:
        checkpoint.load(path, template)
    msg = str(e.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg
    assert "pickle" not in msg.lower()
    return msg


def test_checkpoint_round_trip(saved):
    tree, meta = checkpoint.load(saved, TREE)
    assert meta == META and np.array_equal(tree["a"], TREE["a"])
    assert np.array_equal(tree["b"]["c"], TREE["b"]["c"])
    assert checkpoint.read_meta(saved) == META


def test_checkpoint_error_is_a_value_error():
    assert issubclass(CheckpointError, ValueError)


def test_missing_file(tmp_path):
    assert "no such file" in _refused(str(tmp_path / "nope.npz"))


def test_directory_instead_of_a_file(tmp_path):
    assert "cannot read" in _refused(str(tmp_path))


def test_os_error_while_opening(saved, monkeypatch):
    def denied(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(checkpoint.np, "load", denied)
    assert _refused(saved).endswith("cannot read (Permission denied)")


@pytest.mark.parametrize("data", [
    b"",
    b"x",
    np.random.default_rng(0).bytes(300),
    pickle.dumps({"a": 1}),
    b"PK\x03\x04" + np.random.default_rng(1).bytes(300),
], ids=["empty", "one-byte", "random", "pickle", "zip-magic-then-junk"])
def test_foreign_bytes_are_not_a_checkpoint(tmp_path, data):
    path = str(tmp_path / "checkpoint.npz")
    with open(path, "wb") as f:
        f.write(data)
    msg = _refused(path)
    assert "not a zacl checkpoint" in msg or "damaged" in msg or "empty file" in msg


@pytest.mark.parametrize("keep", [0.1, 0.5, 0.9, -1])
def test_truncated_file(saved, keep):
    raw = open(saved, "rb").read()
    with open(saved, "wb") as f:
        f.write(raw[:int(len(raw) * keep)] if keep > 0 else raw[:-1])
    _refused(saved)


def _leaf_offset(path: str, leaf: np.ndarray) -> int:
    raw = open(path, "rb").read()
    at = raw.find(leaf.tobytes())
    assert at > 0
    return at


def test_flipped_byte_in_leaf_data_fails_the_crc(saved):
    at = _leaf_offset(saved, TREE["a"]) + TREE["a"].nbytes // 2
    with open(saved, "r+b") as f:
        f.seek(at)
        byte = f.read(1)
        f.seek(at)
        f.write(bytes([byte[0] ^ 0x01]))
    assert _refused(saved) == f"{saved}: damaged (CRC check failed)"


def test_no_single_byte_flip_loads_different_data(saved):
    """Flip each byte of a small checkpoint in turn: it loads the very same data (a zip
    header field nobody reads, e.g. a timestamp) or raises CheckpointError, never
    anything else."""
    small = {"x": np.arange(3, dtype=np.float32)}
    checkpoint.save(saved, small, META)
    raw = open(saved, "rb").read()
    for i in range(len(raw)):
        flipped = bytearray(raw)
        flipped[i] ^= 0xFF
        with open(saved, "wb") as f:
            f.write(flipped)
        try:
            tree, meta = checkpoint.load(saved, small)
        except CheckpointError as e:
            assert "pickle" not in str(e).lower(), (i, str(e))
            continue
        assert np.array_equal(tree["x"], small["x"]) and meta == META, i


def test_single_npy_array_is_not_a_checkpoint(tmp_path):
    path = str(tmp_path / "checkpoint.npz")
    with open(path, "wb") as f:
        np.save(f, np.zeros(3))
    assert "single .npy array" in _refused(path)


def _write_npz(tmp_path, **arrays) -> str:
    path = str(tmp_path / "checkpoint.npz")
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


LEAF = {"a": np.zeros(3, np.float32)}
PATHS = np.array(["['a']"])


@pytest.mark.parametrize("drop", ["__paths__", "__meta__"])
def test_archive_without_paths_or_meta_is_not_a_checkpoint(tmp_path, drop):
    arrays = {"leaf00000": LEAF["a"], "__paths__": PATHS, "__meta__": np.array("{}")}
    del arrays[drop]
    assert _refused(_write_npz(tmp_path, **arrays), LEAF).endswith(
        f"not a zacl checkpoint (no {drop} entry)")


def test_missing_leaf_is_damage(tmp_path):
    path = _write_npz(tmp_path, __paths__=PATHS, __meta__=np.array("{}"))
    assert _refused(path, LEAF).endswith("damaged (no leaf00000 entry)")


def test_meta_that_is_not_json(tmp_path):
    path = _write_npz(tmp_path, leaf00000=LEAF["a"], __paths__=PATHS,
                      __meta__=np.array("{not json"))
    assert "meta data is not valid JSON" in _refused(path, LEAF)


def test_meta_that_is_not_an_object(tmp_path):
    path = _write_npz(tmp_path, leaf00000=LEAF["a"], __paths__=PATHS, __meta__=np.array("[1]"))
    assert "meta data is not a JSON object" in _refused(path, LEAF)


def test_paths_that_are_not_strings(tmp_path):
    path = _write_npz(tmp_path, leaf00000=LEAF["a"], __paths__=np.array([1.0]),
                      __meta__=np.array("{}"))
    assert "__paths__" in _refused(path, LEAF)


def test_object_leaf_is_refused_without_pickle_advice(tmp_path):
    path = _write_npz(tmp_path, leaf00000=np.array([{"x": 1}], dtype=object),
                      __paths__=PATHS, __meta__=np.array("{}"))
    assert "damaged" in _refused(path, LEAF)


def test_read_meta_of_a_damaged_file(tmp_path):
    path = str(tmp_path / "checkpoint.npz")
    with open(path, "wb") as f:
        f.write(b"junk")
    with pytest.raises(CheckpointError, match="not a zacl checkpoint"):
        checkpoint.read_meta(path)


@pytest.mark.parametrize("template, what", [
    ({"a": TREE["a"]}, "structure"),
    ({**TREE, "d": np.zeros(1)}, "structure"),
    ({**TREE, "a": np.zeros(5, np.float32)}, "expected float32(5,)"),
    ({**TREE, "a": TREE["a"].astype(np.float64)}, "expected float64(64,)"),
])
def test_other_configuration_is_a_checkpoint_error(saved, template, what):
    assert what in _refused(saved, template)


def test_optional_leaf_may_be_missing(saved):
    template = {**TREE, "b": {"c": TREE["b"]["c"], "born": np.zeros(2, np.int32)}}
    tree, _ = checkpoint.load(saved, template, optional=("['born']",))
    assert np.array_equal(tree["b"]["born"], np.zeros(2, np.int32))


# ---- checkpoint.save: failed writes ------------------------------------------------------


def _disk_full(f, **arrays):
    f.write(b"PK\x03\x04 half an archive")
    raise OSError(errno.ENOSPC, "No space left on device")


def test_failed_write_keeps_the_previous_checkpoint_and_no_temp_file(saved, monkeypatch):
    before = open(saved, "rb").read()
    monkeypatch.setattr(checkpoint.np, "savez", _disk_full)
    with pytest.raises(CheckpointWriteError) as e:
        checkpoint.save(saved, {"a": np.ones(3)}, {"iteration": 4})
    assert isinstance(e.value, OSError) and e.value.errno == errno.ENOSPC
    assert str(e.value) == f"{saved}: checkpoint not written (No space left on device)"
    assert os.listdir(os.path.dirname(saved)) == ["checkpoint.npz"]
    assert open(saved, "rb").read() == before
    monkeypatch.undo()
    assert checkpoint.load(saved, TREE)[1] == META


def test_interrupted_write_removes_the_temp_file(saved, monkeypatch):
    def interrupted(f, **arrays):
        f.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(checkpoint.np, "savez", interrupted)
    with pytest.raises(KeyboardInterrupt):
        checkpoint.save(saved, TREE, META)
    assert os.listdir(os.path.dirname(saved)) == ["checkpoint.npz"]


def test_write_into_a_missing_directory(tmp_path):
    path = str(tmp_path / "gone" / "checkpoint.npz")
    with pytest.raises(CheckpointWriteError, match="checkpoint not written") as e:
        checkpoint.save(path, TREE)
    assert e.value.errno == errno.ENOENT and e.value.filename == path


def test_clean_temp_files_removes_only_this_modules_temp_files(tmp_path):
    leftovers = [".ckpt-abc_1234.npz", ".ckpt-zz9.npz"]
    others = ["checkpoint.npz", ".ckpt-keep.txt", "ckpt-x.npz", ".ckpt-.npz", "notes.ckpt-a.npz"]
    for name in leftovers + others:
        (tmp_path / name).write_bytes(b"x")
    (tmp_path / ".ckpt-dir.npz").mkdir()
    assert checkpoint.clean_temp_files(str(tmp_path)) == 2
    assert sorted(os.listdir(tmp_path)) == sorted(others + [".ckpt-dir.npz"])
    assert checkpoint.clean_temp_files(str(tmp_path)) == 0
    assert checkpoint.clean_temp_files(str(tmp_path / "missing")) == 0


def test_fingerprint_diff_ignores_host_keys_an_older_zacl_stored():
    from zacl.rundir import HOST_KEYS, fingerprint_diff
    now = {"format": 2, "config": {"lr": 3e-4}, "seeds": [0], "env_params": {"horizon": 25}}
    older = {**now, "config": {"lr": 3e-4, **{k: 7 for k in HOST_KEYS}}}
    assert fingerprint_diff(older, now) == []
    changed = {**older, "config": {**older["config"], "lr": 1e-3}}
    assert fingerprint_diff(changed, now) == ["lr"]
    assert fingerprint_diff({**now, "env_params": {"horizon": 50}}, now) == ["env.horizon"]
