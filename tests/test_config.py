"""Config loading: inheritance, overrides, type checking, Hyper under vmap, the programs' part
of a config."""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import pytest

from igslam_jax.config import (
    CONFIG_DIR,
    Hyper,
    HyperConfig,
    SlamConfig,
    config_from_dict,
    config_to_dict,
    load_config,
    program_config,
    stack_hypers,
    validate,
)
from igslam_jax.config_ranges import RANGES, range_error
from igslam_jax.errors import UserError

DATASETS = ["base", "synthetic", "synthetic_map", "replica", "tum", "scannet", "euroc", "own"]


@pytest.mark.parametrize("name", DATASETS)
def test_every_shipped_config_loads(name):
    cfg = load_config(CONFIG_DIR / f"{name}.yaml")
    assert isinstance(cfg, SlamConfig)
    assert cfg.camera.H_out % 8 == 0 and cfg.camera.W_out % 8 == 0


def test_replica_intrinsics_at_working_resolution():
    # IG-SLAM's Replica working camera: fx 320, fy 282.35, cx 319.73, cy 159.76 at 640x320
    fx, fy, cx, cy = load_config(CONFIG_DIR / "replica.yaml").camera.intrinsics_out()
    assert (round(fx, 2), round(fy, 2), round(cx, 2), round(cy, 2)) == (
        320.0,
        282.35,
        319.73,
        159.76,
    )


def test_scannet_crop_and_dataset_values():
    cfg = load_config(CONFIG_DIR / "scannet.yaml")
    fx, fy, cx, cy = cfg.camera.intrinsics_out()
    # resize 640x480 -> 352x256, then crop 16 / 8 pixels per side
    assert fx == pytest.approx(577.590698 * 352 / 640)
    assert cx == pytest.approx(318.905426 * 352 / 640 - 16)
    assert cy == pytest.approx(242.683609 * 256 / 480 - 8)
    assert (cfg.mapping.window_size, cfg.mapping.iters_per_level) == (5, 5)


def test_inheritance_chain(tmp_path):
    (tmp_path / "parent.yaml").write_text("inherit_from: tum.yaml\nmapping:\n  window_size: 7\n")
    (tmp_path / "child.yaml").write_text("inherit_from: parent.yaml\ndata:\n  start_idx: 3\n")
    # parent lives next to child; tum.yaml is found in the shipped config folder
    (tmp_path / "tum.yaml").write_text((CONFIG_DIR / "tum.yaml").read_text())
    (tmp_path / "base.yaml").write_text((CONFIG_DIR / "base.yaml").read_text())
    cfg = load_config(tmp_path / "child.yaml")
    assert cfg.mapping.window_size == 7  # from parent
    assert cfg.data.start_idx == 3  # from child
    assert cfg.mapping.iters_per_level == 4  # from tum.yaml
    assert cfg.tracking.warmup == 8  # from base.yaml


def test_set_overrides_any_key():
    sets = ["camera.fx=100.5", "mapping.pyramid_scales=[0.5, 1.0]", "mapping.thetas=[]"]
    cfg = load_config(None, [*sets, "hyper.alpha=0.25"])
    assert cfg.camera.fx == 100.5
    assert cfg.mapping.pyramid_scales == (0.5, 1.0)
    assert float(cfg.hyper.to_hyper().alpha) == 0.25


@pytest.mark.parametrize("name", [d for d in DATASETS if d != "base"])
def test_cpu_overlay_applies_over_every_dataset_config(name):
    own = load_config(CONFIG_DIR / f"{name}.yaml")
    cpu = load_config([CONFIG_DIR / f"{name}.yaml", CONFIG_DIR / "cpu.yaml"])
    m, o = cpu.mapping, own.mapping

    def renders(c):  # forward + backward renders per keyframe
        return len(c.pyramid_scales) * c.iters_per_level * (c.window_size + c.random_views)

    assert renders(m) < renders(o) and m.post_process_iters < o.post_process_iters
    # only mapping iterations and views change: same data, camera, tracking and capacities
    assert dataclasses.replace(cpu, mapping=o) == own
    assert (m.g_max, m.pyramid_scales, m.insert_mask) == (o.g_max, o.pyramid_scales, o.insert_mask)


def test_several_config_files_merge_in_order_like_inherit_from(tmp_path):
    (tmp_path / "a.yaml").write_text("mapping:\n  window_size: 7\n  random_views: 3\n")
    (tmp_path / "b.yaml").write_text("mapping:\n  window_size: 2\ndata:\n  start_idx: 4\n")
    (tmp_path / "ab.yaml").write_text("inherit_from: a.yaml\nmapping:\n  window_size: 2\n")
    tum = CONFIG_DIR / "tum.yaml"
    cfg = load_config([tum, tmp_path / "a.yaml", tmp_path / "b.yaml"], ["data.stride=2"])
    assert (cfg.mapping.window_size, cfg.mapping.random_views) == (2, 3)  # b over a
    assert (cfg.data.start_idx, cfg.data.stride, cfg.camera.W_out) == (4, 2, 512)
    assert cfg.mapping.iters_per_level == 4  # from tum.yaml, below both overlays
    chained = load_config([tum, tmp_path / "ab.yaml"])
    assert chained.mapping == load_config([tum, tmp_path / "a.yaml", tmp_path / "b.yaml"]).mapping
    with pytest.raises(UserError, match=r"mapping\.bogus"):
        (tmp_path / "bad.yaml").write_text("mapping:\n  bogus: 1\n")
        load_config([tum, tmp_path / "bad.yaml"])


@pytest.mark.parametrize(
    "override, key",
    [
        ("mapping.nonexistent=1", "mapping.nonexistent"),
        ("nosection.x=1", "nosection"),
        ("mapping.window_size=abc", "mapping.window_size"),
        ("mapping.covariance_mask=3", "mapping.covariance_mask"),
        ("camera.fx=[1,2]", "camera.fx"),
        ("mapping=5", "mapping"),
    ],
)
def test_bad_keys_and_types_name_the_key(override, key):
    with pytest.raises(UserError, match=key.replace(".", r"\.")):
        load_config(None, [override])


def test_unknown_key_in_file_is_named(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("inherit_from: synthetic.yaml\ntracking:\n  warmpu: 3\n")
    (tmp_path / "synthetic.yaml").write_text((CONFIG_DIR / "synthetic.yaml").read_text())
    (tmp_path / "base.yaml").write_text((CONFIG_DIR / "base.yaml").read_text())
    with pytest.raises(UserError, match=r"tracking\.warmpu"):
        load_config(p)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(UserError, match="not found"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("mapping: [1, 2\n")
    with pytest.raises(UserError, match="bad.yaml"):
        load_config(bad)


def test_config_round_trips_through_dict():
    cfg = load_config(CONFIG_DIR / "euroc.yaml")
    assert config_from_dict(config_to_dict(cfg)) == cfg
    hash(cfg)  # static config must be hashable (closed over by jit)


def test_hyper_is_a_vmappable_pytree():
    hc = load_config(None).hyper
    hypers = [hc.to_hyper(lr_means_init=v) for v in (1e-4, 2e-4, 3e-4)]
    batch = stack_hypers(hypers)
    assert batch.lr_means_init.shape == (3,)

    def f(h: Hyper):
        return jnp.log(h.lr_means_init) * h.alpha

    out = jax.jit(jax.vmap(f))(batch)
    expect = jnp.stack([f(h) for h in hypers])
    assert jnp.allclose(out, expect)
    assert {f.name for f in dataclasses.fields(Hyper)} == set(dataclasses.asdict(hc))


def test_program_config_keeps_what_programs_read():
    base, replica = load_config(None), load_config("replica.yaml")
    size = dict(H_out=base.camera.H_out, W_out=base.camera.W_out)
    other = dataclasses.replace(
        base,
        data=replica.data,
        camera=dataclasses.replace(replica.camera, **size),
        run=dataclasses.replace(base.run, seed=7),
        hyper=dataclasses.replace(base.hyper, alpha=0.9),
    )
    p = program_config(base)
    assert program_config(other) == p and hash(program_config(other)) == hash(p)
    assert (p.tracking, p.mapping, p.eval) == (base.tracking, base.mapping, base.eval)
    assert (p.camera.H_out, p.camera.W_out) == (base.camera.H_out, base.camera.W_out)
    for changed in (
        dataclasses.replace(base, camera=dataclasses.replace(base.camera, H_out=96)),
        dataclasses.replace(base, mapping=dataclasses.replace(base.mapping, g_max=10)),
    ):
        assert program_config(changed) != p


@pytest.mark.parametrize(
    "override, key",
    [
        ("camera.H_out=44", "camera.H_out/W_out"),
        ("tracking.update_operator=raft", "tracking.update_operator"),
        ("tracking.update_operator=droid", "tracking.weights"),
        ("tracking.kf_max=10", "tracking.kf_max"),
        ("tracking.warmup=2", "tracking.warmup"),
        ("mapping.thetas=[2.0, 3.0]", "mapping.thetas"),
        ("mapping.init_scale=big", "mapping.init_scale"),
        ("mapping.insert_mask=some", "mapping.insert_mask"),
        ("mapping.init_opacity=1.0", "mapping.init_opacity"),
        ("mapping.backend=cuda", "mapping.backend"),
        ("eval.every=0", "eval.every"),
        ("eval.align=sim4", "eval.align"),
    ],
)
def test_inconsistent_values_are_refused_at_load_naming_the_key(override, key):
    with pytest.raises(UserError, match=f"config keys? '{key}'") as e:
        load_config(None, [override])
    assert "\n" not in str(e.value)


def test_hyper_has_the_fields_and_defaults_of_its_yaml_section():
    """Each knob is declared once (a `HyperConfig` field): the traced `Hyper` has the same
    fields, as float32 scalars of the configured values."""
    hc = HyperConfig()
    h = hc.to_hyper()
    assert [f.name for f in dataclasses.fields(Hyper)] == [
        f.name for f in dataclasses.fields(HyperConfig)
    ]
    for f in dataclasses.fields(HyperConfig):
        leaf = getattr(h, f.name)
        assert leaf.dtype == jnp.float32 and leaf.shape == ()
        assert float(leaf) == pytest.approx(getattr(hc, f.name), rel=1e-6)


def _outside(bound) -> list[float]:
    """Values just outside `bound` (a `config_ranges.Bound`), each side it has."""
    out = []
    if bound.low is not None:
        out.append(bound.low if bound.open_low else bound.low - 1)
    if bound.high is not None:
        out.append(bound.high + 0.5 if not bound.open_high else bound.high)
    return out


def _with_key(cfg: SlamConfig, key: str, value) -> SlamConfig:
    """`cfg` with the dotted `key` replaced by `value` (no checks: `validate` is under test)."""
    section, name = key.split(".")
    return dataclasses.replace(
        cfg, **{section: dataclasses.replace(getattr(cfg, section), **{name: value})}
    )


@pytest.mark.parametrize("key", sorted(RANGES))
def test_every_range_is_checked_naming_its_key(key):
    """Each key of `RANGES` exists, its default is in range, and a value just outside its
    interval (for a list: as one element) is refused by `validate` naming the key."""
    cfg = load_config(None)
    section, name = key.split(".")
    default = getattr(getattr(cfg, section), name)
    assert range_error(key, default) is None, default
    for bad in _outside(RANGES[key]):
        value = (bad,) if isinstance(default, tuple) else type(default)(bad)
        with pytest.raises(UserError, match=f"config key '{re.escape(key)}': must be ") as e:
            validate(_with_key(cfg, key, value))
        assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    "override, key",
    [
        ("mapping.g_max=0", "mapping.g_max"),
        ("camera.H=0", "camera.H"),
        ("camera.W_out=-8", "camera.W_out"),
        ("camera.fx=0", "camera.fx"),
        ("camera.cx=.nan", "camera.cx"),
        ("camera.distortion=[0.1, .inf, 0, 0]", "camera.distortion"),
        ("mapping.pyramid_scales=[]", "mapping.pyramid_scales"),
        ("mapping.depth_weight=inv_cube", "mapping.depth_weight"),
        ("mapping.mask_uncertainty=maxmin", "mapping.mask_uncertainty"),
        ("mapping.mask_relative_threshold=-1", "mapping.mask_relative_threshold"),
        ("tracking.upsample=bicubic", "tracking.upsample"),
        ("hyper.lr_tau=.inf", "hyper.lr_tau"),
    ],
)
def test_sizes_intrinsics_and_knobs_are_refused_at_load_naming_the_key(override, key):
    with pytest.raises(UserError, match=f"config key '{re.escape(key)}'"):
        load_config(None, [override])


def test_working_size_zero_is_chosen_from_the_raw_size():
    """H_out = 0 is no error: the readers (the built-in scene too) choose the working size."""
    from igslam_jax.data.synthetic import SyntheticDataset

    cfg = load_config(None, ["camera.H_out=0", "data.synthetic.num_frames=2"])
    ds = SyntheticDataset(cfg, cache_dir=None)
    assert (ds.camera.H_out, ds.camera.W_out) == (cfg.camera.H, cfg.camera.W)
    assert ds[0].image.shape == (cfg.camera.H, cfg.camera.W, 3)


@pytest.mark.parametrize("text", ["", "# only a comment\n"])
def test_an_empty_config_file_is_refused(tmp_path, text):
    """An empty file would silently mean the built-in scene's defaults: refused, naming it."""
    path = tmp_path / "empty.yaml"
    path.write_text(text)
    with pytest.raises(UserError, match="empty.yaml: empty config file"):
        load_config(path)
