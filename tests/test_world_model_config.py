"""WMConfig checks itself: the field and the reason, whoever builds it (the CLI's --set, a
resumed run's config.json, a checkpoint)."""
import json

import pytest

from l2s.world_model.config import ConfigError, WMConfig


@pytest.mark.parametrize("overrides, message", [
    ({"envs": 0}, "envs: must be >= 1, got 0"),
    ({"prefill": -1}, "prefill: must be >= 0, got -1"),
    ({"hidden": "x"}, "hidden: expected an integer, got 'x'"),
    ({"batch": 3.0}, "batch: expected an integer, got 3.0"),
    ({"seq": True}, "seq: expected int, got True"),
    ({"gamma": 1.5}, "gamma: must be in [0, 1], got 1.5"),
    ({"lr_model": -1e-4}, "lr_model: expected a finite number >= 0, got -0.0001"),
    ({"grad_clip": float("inf")}, "grad_clip: expected a finite number >= 0, got inf"),
    ({"entropy": None}, "entropy: expected a finite number >= 0, got None"),
])
def test_a_bad_value_names_the_field_and_the_reason(overrides, message):
    with pytest.raises(ConfigError) as info:
        WMConfig(**overrides)
    assert str(info.value) == message and info.value.field == next(iter(overrides))
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        WMConfig().with_overrides(overrides)


def test_unknown_fields_are_refused_by_name():
    with pytest.raises(ConfigError, match=r"unknown setting\(s\) \['nope'\]") as info:
        WMConfig().with_overrides({"nope": 1, "envs": 2})
    assert info.value.field is None


def test_valid_values_are_kept_and_integers_become_floats_for_float_fields():
    cfg = WMConfig().with_overrides({"envs": 2, "prefill": 0, "gamma": 1, "lr_model": 0})
    assert (cfg.envs, cfg.prefill) == (2, 0)
    assert cfg.gamma == 1.0 and isinstance(cfg.gamma, float) and isinstance(cfg.lr_model, float)
    assert WMConfig(**json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert WMConfig() == WMConfig(**WMConfig().to_dict())


def test_the_shipped_config_is_valid():
    from l2s.world_model.checkpoints import DEFAULT_CHECKPOINT

    with open(f"{DEFAULT_CHECKPOINT}/config.json") as fh:
        assert WMConfig(**json.load(fh)["world_model"]) == WMConfig()
