import json

import pytest
import torch

from phorhum_cli.config import ModelConfig
from phorhum_cli.errors import CheckpointError
from phorhum_cli.io.checkpoints import load_model, save_model
from phorhum_cli.model.phorhum import build_model


def test_round_trip(tmp_path):
    torch.manual_seed(3)
    m = build_model(ModelConfig.tiny())
    p = tmp_path / "m.safetensors"
    save_model(m, p, extra={"step": 12})
    m2 = load_model(p)
    assert m2.cfg == m.cfg
    for (k, a), (k2, b) in zip(m.state_dict().items(), m2.state_dict().items()):
        assert k == k2 and torch.equal(a, b)


def test_half_round_trip_is_close(tmp_path):
    m = build_model(ModelConfig.tiny())
    p = tmp_path / "h.safetensors"
    save_model(m, p, half=True)
    m2 = load_model(p)
    for a, b in zip(m.parameters(), m2.parameters()):
        assert (a - b).abs().max() < 1e-2 * max(1.0, a.abs().max().item())


def _expect(path, words):
    with pytest.raises(CheckpointError) as ei:
        load_model(path)
    msg = str(ei.value)
    assert str(path) in msg and "\n" not in msg
    assert any(w in msg for w in words), msg


def test_missing(tmp_path):
    _expect(tmp_path / "nope.safetensors", ["does not exist"])


def test_directory(tmp_path):
    _expect(tmp_path, ["directory"])


def test_truncated(tmp_path, tiny_checkpoint):
    data = tiny_checkpoint.read_bytes()
    p = tmp_path / "t.safetensors"
    p.write_bytes(data[: len(data) // 2])
    _expect(p, ["truncated"])
    p.write_bytes(data[:4])
    _expect(p, ["truncated"])


def test_not_a_checkpoint(tmp_path):
    p = tmp_path / "x.safetensors"
    p.write_bytes(b"PK\x03\x04 this is a zip or a pickle, not safetensors" * 10)
    _expect(p, ["not a safetensors"])


def test_foreign_safetensors(tmp_path):
    from safetensors.torch import save_file

    p = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(3)}, str(p))
    _expect(p, ["not a phorhum checkpoint"])


def test_wrong_architecture(tmp_path):
    from safetensors.torch import save_file

    m = build_model(ModelConfig.tiny())
    state = {k: v for k, v in m.state_dict().items()}
    state.pop(next(iter(state)))
    p = tmp_path / "arch.safetensors"
    save_file(state, str(p), metadata={"format": "phorhum/1", "model_config": m.cfg.to_json()})
    _expect(p, ["does not match its architecture"])


def test_bad_config_json(tmp_path):
    from safetensors.torch import save_file

    p = tmp_path / "cfg.safetensors"
    save_file({"w": torch.zeros(1)}, str(p), metadata={"format": "phorhum/1", "model_config": json.dumps({"mlp_depth": 1})})
    _expect(p, ["invalid model config"])
