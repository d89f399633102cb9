"""Every shipped recipe resolves to the configuration it always did, and says only what it changes."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from lidarodom.training.config import TrainConfig, list_recipes, load_config, recipe_path

# Each recipe's resolved TrainConfig (model_dump(mode="json")), taken when the recipes still
# spelled out every value: a recipe may shrink, its configuration may not change.
RESOLVED = json.loads((Path(__file__).parent / "resolved_recipes.json").read_text())


def test_the_stored_configurations_cover_every_recipe():
    assert sorted(RESOLVED) == list_recipes()


@pytest.mark.parametrize("name", sorted(RESOLVED))
def test_every_recipe_resolves_to_its_stored_configuration(name):
    config = load_config(name)
    assert config.model_dump(mode="json") == RESOLVED[name]
    assert config == TrainConfig(**RESOLVED[name])


@pytest.mark.parametrize("name", [n for n in sorted(RESOLVED) if n != "default"])
def test_a_recipe_other_than_default_keeps_only_the_values_it_changes(name):
    defaults = TrainConfig().model_dump(mode="json")
    tree = tomllib.loads(recipe_path(name).read_text())
    for section, values in tree.items():
        assert isinstance(values, dict), f"{name}: {section} = {values!r} at the top level"
        for key, value in values.items():
            assert value != defaults[section][key], f"{name}: {section}.{key} = {value!r} is the default"


def test_a_recipe_naming_another_network_does_not_inherit_the_default_networks_arguments(tmp_path):
    recipe = tmp_path / "mine.toml"
    recipe.write_text('[model]\nname = "corrnet"\n\n[optim]\nepochs = 2\n')
    config = load_config(recipe)
    assert config.recipe == "mine"
    assert (config.model.name, config.model.kwargs, config.optim.epochs) == ("corrnet", {}, 2)
    assert config.optim.lr == TrainConfig().optim.lr and config.data == TrainConfig().data


def test_a_recipe_naming_the_default_network_keeps_its_arguments(tmp_path):
    recipe = tmp_path / "wider.toml"
    recipe.write_text('[model]\nname = "odonet"\n')
    assert load_config(recipe).model == TrainConfig().model
