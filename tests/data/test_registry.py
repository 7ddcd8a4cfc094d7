"""`open_dataset` dispatch and its config errors."""

from __future__ import annotations

import importlib

import pytest

from igslam_jax.config import load_config
from igslam_jax.data.registry import READERS, open_dataset
from igslam_jax.errors import UserError


def test_unknown_dataset_names_the_key():
    with pytest.raises(UserError, match=r"'data.dataset': unknown dataset 'kitti'"):
        open_dataset(load_config(None, ["data.dataset=kitti", "data.path=/tmp"]))


@pytest.mark.parametrize("name", ["tum", "replica", "scannet", "euroc", "folder", "video"])
def test_empty_path_names_the_key(name):
    with pytest.raises(UserError, match=r"'data.path': empty"):
        open_dataset(load_config(None, [f"data.dataset={name}"]))


@pytest.mark.parametrize("name", sorted(READERS))
def test_every_reader_class_exists(name):
    module, cls = READERS[name]
    assert isinstance(getattr(importlib.import_module(module), cls), type)
