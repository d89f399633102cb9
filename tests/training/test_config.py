"""Training configuration: one source of truth for the defaults, generic overrides."""

from __future__ import annotations

import pytest

from lidarodom.training.config import TrainConfig, list_recipes, load_config, parse_overrides


def test_the_python_defaults_are_the_default_recipe():
    assert load_config("default") == TrainConfig()
    assert {"default", "paper"} <= set(list_recipes())


def test_recipes_ship_inside_the_package():
    from lidarodom.training import config

    assert config.RECIPES_DIR.parent == __import__("pathlib").Path(config.__file__).parent


def test_set_parses_toml_values_and_reaches_any_field():
    overrides = parse_overrides(
        [
            "optim.lr=1e-3",
            "data.scale_range=[0.8, 1.2]",
            "run.precision=fp32",
            "model.kwargs.width=8",
            "data.mirror=false",
        ]
    )
    assert overrides == {
        "optim.lr": 1e-3,
        "data.scale_range": [0.8, 1.2],
        "run.precision": "fp32",
        "model.kwargs.width": 8,
        "data.mirror": False,
    }
    cfg = TrainConfig().with_overrides(**overrides)
    assert cfg.optim.lr == 1e-3 and cfg.data.scale_range == (0.8, 1.2) and not cfg.data.mirror
    assert cfg.model.kwargs["width"] == 8 and cfg.model.kwargs["fc"] == 512  # the other kwargs kept


def test_a_new_model_name_drops_the_old_models_kwargs():
    cfg = TrainConfig().with_overrides(**{"model.name": "paper"})
    assert cfg.model.name == "paper" and cfg.model.kwargs == {}


@pytest.mark.parametrize("bad", ["optim.lrr=1", "nosection=1", "optim=3", "data.mirror.x=1"])
def test_unknown_keys_are_refused(bad):
    with pytest.raises(ValueError, match="unknown config key|extra|validation"):
        TrainConfig().with_overrides(**parse_overrides([bad]))


def test_set_without_a_value_is_refused():
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_overrides(["optim.lr"])


def test_target_weights_are_two_positive_numbers():
    cfg = TrainConfig().with_overrides(**parse_overrides(["optim.target_weights=[0.75, 1.25]"]))
    assert cfg.optim.target_weights == (0.75, 1.25)
    for bad in ("[1.0, 0.0]", "[1.0]", "[1.0, -2.0]"):
        with pytest.raises(ValueError):
            TrainConfig().with_overrides(**parse_overrides([f"optim.target_weights={bad}"]))


@pytest.mark.parametrize("bad", ["optim.lr=inf", "optim.lr=nan", "optim.weight_decay=inf", "data.stop_noise=nan"])
def test_every_float_must_be_finite(bad):
    """`--set optim.lr=inf` passed `gt=0` and trained a network of NaNs to "completed"."""
    from lidarodom.io_utils import one_line

    with pytest.raises(ValueError) as refused:
        TrainConfig().with_overrides(**parse_overrides([bad]))
    assert one_line(refused.value) == f"{bad.partition('=')[0]}: Input should be a finite number"  # as the CLI says


def test_init_alone_leaves_the_network_to_the_checkpoint():
    """A recipe or API call that sets only model.init must not carry the default network's name into the
    contradiction check (it would refuse "--model odonet" that nobody gave)."""
    from lidarodom.training.config import ModelConfig

    assert ModelConfig(init="default").name is None and ModelConfig(init="default").kwargs == {}
    assert ModelConfig(init="default", name="corrnet").name == "corrnet"  # given: checked against the checkpoint
