"""Model archives are data: malicious archives (a pickle payload in ``data``, a pickle in ``policy.pth``, a
symlinked or unknown member) run nothing and give a clear error at every loading entry point -
``training.policy.load``, ``swarm-eval --policy``, ``swarm-eval --rerun`` and ``swarm-train --resume``; the
shipped model loads without unpickling and acts exactly as SB3's own load of that trusted file."""

from __future__ import annotations

import base64
import csv
import io
import json
import pickle
import shutil
import stat
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.evaluate import main as eval_main
from training import policy as trained
from training import train as cli
from training.archive import META, read_archive

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "training" / "models" / "cup_tapf"


class Payload:
    """Unpickling this creates ``marker``: proof that code from the file ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {name: zf.read(name) for name in zf.namelist()}


def _write(path: Path, members: dict[str, bytes], symlink: str | None = None) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, blob in members.items():
            info = zipfile.ZipInfo(name)
            if name == symlink:
                info.external_attr = (stat.S_IFLNK | 0o777) << 16
            zf.writestr(info, blob)
    return path


def _evil_data(marker: Path) -> bytes:
    data = json.loads(_members(SHIPPED / "model.zip")["data"])
    blob = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    for key in ("policy_class", "observation_space", "action_space", "lr_schedule", "clip_range", "policy_kwargs"):
        data[key][":serialized:"] = blob
    return json.dumps(data).encode()


def _evil_weights(marker: Path) -> bytes:
    buf = io.BytesIO()
    torch.save({"mlp_extractor.policy_net.0.weight": Payload(marker)}, buf)
    return buf.getvalue()


def malicious_archives(folder: Path, marker: Path) -> dict[str, Path]:
    """Beside copies of the shipped config and scenario (which a pre-``swarm_apf.json`` archive needs)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("config.toml", "scenario.toml"):
        shutil.copyfile(SHIPPED / name, folder / name)
    good = _members(SHIPPED / "model.zip")
    return {
        "pickle in data": _write(folder / "data.zip", {**good, "data": _evil_data(marker)}),
        "pickle in policy.pth": _write(folder / "pth.zip", {**good, "policy.pth": _evil_weights(marker)}),
        "pickle in optimizer": _write(folder / "opt.zip", {**good, "policy.optimizer.pth": _evil_weights(marker)}),
        "symlinked member": _write(folder / "link.zip", good, symlink="policy.pth"),
        "unknown member": _write(folder / "extra.zip", {**good, "payload.py": b"import os\n"}),
        "not a zip": folder / "junk.zip",
    }


@pytest.fixture
def evil(tmp_path):
    marker = tmp_path / "code_ran"
    archives = malicious_archives(tmp_path / "models", marker)
    archives["not a zip"].write_bytes(b"PK\x03\x04 not really")
    return marker, archives


def test_the_payload_is_live_when_unpickled(tmp_path):
    # The check below means something only if unpickling the payload does run code.
    marker = tmp_path / "ran"
    pickle.loads(pickle.dumps(Payload(marker)))
    assert marker.exists()


def test_the_data_payload_runs_under_sb3s_own_load(tmp_path):
    # What training.policy.load used to do: SB3 unpickles `data` (kept here as the proof that the file is hostile).
    from stable_baselines3 import PPO

    marker = tmp_path / "ran"
    archives = malicious_archives(tmp_path / "m", marker)
    with pytest.raises(Exception):  # noqa: B017 - the payload returns None where SB3 expects a class
        PPO.load(archives["pickle in data"], device="cpu")
    assert marker.exists()


def test_policy_load_refuses_every_malicious_archive(evil):
    marker, archives = evil
    for what, path in archives.items():
        with pytest.raises(ValueError, match="not a model archive") as err:
            trained.load(path)
        assert str(path) in str(err.value), what
        assert not marker.exists(), what


def test_swarm_eval_policy_and_rerun_refuse_them(evil, tmp_path, capsys):
    marker, archives = evil
    base = ["--scenario", "apf_vs_nf_a", "--field", "tapf", "--no-figures", "--no-progress"]
    for what, path in archives.items():
        assert eval_main([*base, "--policy", str(path), "--out", str(tmp_path / "o")]) == 2, what
        assert "not a model archive" in capsys.readouterr().err, what
    # --rerun of a results.csv whose policy column points at the archives
    out = tmp_path / "ok"
    assert eval_main([*base, "--policy", "zero", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    for what, path in archives.items():
        rows[0]["policy"] = str(path)
        bad = tmp_path / "rerun.csv"
        with bad.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        assert eval_main(["--rerun", str(bad)]) == 2, what
        assert "not a model archive" in capsys.readouterr().err, what
    assert not marker.exists()


def test_swarm_train_resume_refuses_a_replaced_checkpoint(evil, tmp_path, capsys):
    marker, archives = evil
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    for name in ("config.toml", "scenario.toml"):
        shutil.copyfile(SHIPPED / name, run / name)
    for what in ("pickle in data", "pickle in policy.pth", "pickle in optimizer", "symlinked member", "unknown member"):
        shutil.copyfile(archives[what], run / "checkpoints" / "last.zip")
        assert cli.main(["--out", str(run), "--resume", "--no-progress"]) == 2, what
        assert "not a model archive" in capsys.readouterr().err, what
    assert not marker.exists()


def test_shipped_model_loads_as_data_and_acts_as_sb3_loads_it():
    from stable_baselines3 import PPO

    archive = read_archive(SHIPPED / "model.zip")
    assert META not in _members(SHIPPED / "model.zip")  # made before swarm_apf.json: spec from config beside it
    assert archive.spec.obs_dim == 32 and archive.spec.dim == 2 and archive.spec.u_max == 1.5
    ours = trained.load(SHIPPED)
    model = PPO.load(SHIPPED / "model.zip", device="cpu")  # trusted: the project's own file
    obs = np.random.default_rng(0).normal(size=(500, ours.obs_dim)).astype(np.float32) * 3
    np.testing.assert_array_equal(ours.act_batch(obs), np.clip(model.predict(obs, deterministic=True)[0], -1.5, 1.5))


def test_an_archive_without_its_config_is_refused(tmp_path):
    lone = tmp_path / "lone.zip"
    shutil.copyfile(SHIPPED / "model.zip", lone)
    with pytest.raises(ValueError, match="no swarm_apf.json entry and no config.toml"):
        trained.load(lone)


def test_help_says_models_are_data(capsys):
    for parser in (cli.build_parser(), __import__("baselines.evaluate", fromlist=["x"]).build_parser()):
        text = parser.format_help()
        assert "code-free data" in " ".join(text.split())


def test_a_relu_network_saves_its_activation_and_loads_as_trained(tmp_path):
    """``ppo.activation = "relu"``: the model is built with ReLU layers, its archive says so, and the policy rebuilt
    from the archive (as data) acts as the trained model; an archive without the key is SB3's tanh."""
    from swarm_env.scenarios import get_scenario
    from training.builders import make_model
    from training.checkpoints import atomic_save_model
    from training.config import config_from_mapping
    from training.vec_env import SwarmVecEnv

    cfg = config_from_mapping({"ppo": {"activation": "relu", "net_arch": [16, 16], "batch_size": 64}})
    scenario = get_scenario("single_robot")
    model = make_model(cfg, SwarmVecEnv(scenario, 2), None)
    assert any(isinstance(m, torch.nn.ReLU) for m in model.policy.mlp_extractor.policy_net)
    path = tmp_path / "relu.zip"
    atomic_save_model(model, path, cfg)
    archive = read_archive(path)
    assert archive.spec.activation == "relu"
    loaded = trained.load(path)
    assert any(isinstance(m, torch.nn.ReLU) for m in loaded.model.mlp_extractor.policy_net)
    obs = np.random.default_rng(0).normal(size=(64, loaded.obs_dim)).astype(np.float32)
    want = np.clip(model.predict(obs, deterministic=True)[0], -loaded.u_max, loaded.u_max)
    np.testing.assert_array_equal(loaded.act_batch(obs), want)
    assert read_archive(SHIPPED / "model.zip").spec.activation == "tanh"
    with pytest.raises(ValueError, match=r"ppo.activation must be one of \['tanh', 'relu'\], got 'gelu'"):
        config_from_mapping({"ppo": {"activation": "gelu"}})
    with pytest.raises(ValueError, match="runs with train.backend 'sb3' only"):
        config_from_mapping({"ppo": {"activation": "relu"}, "train": {"backend": "rllib"}})
