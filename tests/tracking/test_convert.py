"""droid.pth conversion: key/shape coverage, errors, reader, orbax round trip."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from igslam_jax.commands import convert_weights
from igslam_jax.errors import UserError
from igslam_jax.tracking.convert import (
    check_params,
    convert_state_dict,
    expected_torch_shapes,
    load_params,
    read_torch_state_dict,
    save_params,
)

# droid.pth group totals as stored (3-channel heads)
GROUP_TOTALS = {
    "fnet": 714_560,
    "cnet": 731_072,
    "update.corr_encoder": 172_800,
    "update.flow_encoder": 99_008,
    "update.weight": 151_043,
    "update.delta": 151_043,
    "update.gru": 1_614_720,
    "update.agg": 370_625,
}


def _synthetic(seed: int = 0, heads: int = 3) -> dict[str, np.ndarray]:
    """A droid.pth-like dict built from the spec's layout rules (module. prefix, OIHW, 3-ch heads)."""
    rng = np.random.default_rng(seed)
    sd = {}
    for key, shape in expected_torch_shapes().items():
        if key.rsplit(".", 1)[0] in ("update.delta.2", "update.weight.2"):
            shape = (heads, *shape[1:])
        sd["module." + key] = rng.normal(size=shape).astype(np.float32)
    return sd


def _group(key: str) -> str:
    parts = key.removeprefix("module.").split(".")
    return parts[0] if parts[0] in ("fnet", "cnet") else ".".join(parts[:2])


def test_expected_layout_matches_spec_counts():
    sd = _synthetic()
    assert len(sd) == 102
    assert sum(a.size for a in sd.values()) == 4_004_871
    totals: dict[str, int] = {}
    for k, a in sd.items():
        totals[_group(k)] = totals.get(_group(k), 0) + a.size
    assert totals == GROUP_TOTALS
    shapes = {k: a.shape for k, a in sd.items()}
    assert shapes["module.update.gru.convz.weight"] == (128, 448, 3, 3)
    assert shapes["module.update.agg.upmask.0.weight"] == (576, 128, 1, 1)
    assert shapes["module.fnet.layer3.0.downsample.0.weight"] == (128, 64, 1, 1)
    assert shapes["module.update.corr_encoder.0.weight"] == (128, 196, 1, 1)


def test_torch_definition_has_the_same_keys_and_shapes():
    torch = pytest.importorskip("torch", reason="compares with the PyTorch definition")
    import torch_droid

    torch.manual_seed(0)
    ref = {"module." + k: tuple(v.shape) for k, v in torch_droid.DroidNet().state_dict().items()}
    assert ref == {k: a.shape for k, a in _synthetic().items()}


def test_convert_transposes_and_slices_heads():
    sd = _synthetic()
    params = convert_state_dict(sd)
    check_params(params, "converted")
    w = sd["module.update.gru.convq.weight"]
    np.testing.assert_array_equal(
        params["update"]["gru"]["convq"]["kernel"], w.transpose(2, 3, 1, 0)
    )
    d = sd["module.update.delta.2.weight"]
    np.testing.assert_array_equal(
        params["update"]["delta_2"]["kernel"], d[:2].transpose(2, 3, 1, 0)
    )
    np.testing.assert_array_equal(
        params["update"]["weight_2"]["bias"], sd["module.update.weight.2.bias"][:2]
    )
    # 2-channel heads and a dict without the prefix are accepted too
    sd2 = {k.removeprefix("module."): v for k, v in _synthetic(heads=2).items()}
    params2 = convert_state_dict(sd2)
    assert params2["update"]["delta_2"]["kernel"].shape == (3, 3, 128, 2)


def test_missing_unexpected_and_misshaped_keys_are_named():
    sd = _synthetic()
    del sd["module.update.gru.convz_glo.bias"]
    with pytest.raises(UserError, match=r"missing key\(s\) module\.update\.gru\.convz_glo\.bias"):
        convert_state_dict(sd, source="droid.pth")
    sd = _synthetic()
    sd["module.update.extra.weight"] = np.zeros(3, np.float32)
    with pytest.raises(UserError, match=r"unexpected key\(s\) module\.update\.extra\.weight"):
        convert_state_dict(sd)
    sd = _synthetic()
    sd["module.fnet.layer2.0.conv1.weight"] = np.zeros((64, 32, 5, 5), np.float32)
    with pytest.raises(
        UserError, match=r"module\.fnet\.layer2\.0\.conv1\.weight has shape \[64, 32, 5, 5\]"
    ):
        convert_state_dict(sd)
    sd = _synthetic()
    sd["module.cnet.conv1.bias"] = {"not": "a tensor"}
    with pytest.raises(UserError, match=r"module\.cnet\.conv1\.bias is a dict, not a tensor"):
        convert_state_dict(sd)
    sd = _synthetic(heads=4)
    with pytest.raises(UserError, match=r"update\.delta\.2\.weight has shape \[4, 128, 3, 3\]"):
        convert_state_dict(sd)


def test_reader_without_torch_matches_torch_save(tmp_path):
    torch = pytest.importorskip("torch", reason="writes a real PyTorch checkpoint")
    sd = _synthetic(seed=3)
    tsd = {k: torch.from_numpy(v) for k, v in sd.items()}
    tsd["module.fnet.conv1.weight"] = tsd["module.fnet.conv1.weight"].transpose(2, 3)  # strided
    path = tmp_path / "droid.pth"
    torch.save(tsd, path)
    got = read_torch_state_dict(path)
    assert list(got) == list(tsd)
    for k, v in tsd.items():
        np.testing.assert_array_equal(got[k], v.numpy(), err_msg=k)


def test_reader_errors(tmp_path):
    with pytest.raises(UserError, match="no such checkpoint file"):
        read_torch_state_dict(tmp_path / "absent.pth")


def test_command_writes_checkpoint_that_loads_back(tmp_path):
    torch = pytest.importorskip("torch", reason="writes a real PyTorch checkpoint")
    sd = _synthetic(seed=4)
    torch.save({k: torch.from_numpy(v) for k, v in sd.items()}, tmp_path / "droid.pth")
    out = tmp_path / "weights"
    args = argparse.Namespace(checkpoint=str(tmp_path / "droid.pth"), out=str(out), force=False)
    assert convert_weights.main(args) == 0
    params = load_params(out)
    np.testing.assert_array_equal(
        params["cnet"]["layer1_1"]["conv2"]["kernel"],
        sd["module.cnet.layer1.1.conv2.weight"].transpose(2, 3, 1, 0),
    )
    with pytest.raises(UserError, match="already exists"):
        convert_weights.main(args)


def test_load_params_names_bad_leaves(tmp_path):
    params = convert_state_dict(_synthetic(seed=5))
    del params["update"]["agg"]["eta_0"]["bias"]
    params["fnet"]["conv2"]["bias"] = np.zeros(7, np.float32)
    save_params(params, tmp_path / "bad")
    with pytest.raises(UserError) as err:
        load_params(tmp_path / "bad")
    msg = str(err.value)
    assert "missing update/agg/eta_0/bias" in msg
    assert "fnet/conv2/bias has shape [7], expected [128]" in msg
    assert "\n" not in msg
    with pytest.raises(UserError, match="no such weights checkpoint"):
        load_params(tmp_path / "absent")
