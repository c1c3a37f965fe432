"""Options several commands share: `--recipe NAME|JSON` (train-general, qualify) picks a named
recipe or changes a recipe's fields; `--device` (every command that runs a model) says where
its tensors live.

    recipe = recipe_with(general_recipe("small"), '{"lr": 1e-4}')
    recipe = recipe_with(general_recipe("small"), "small-gd-real-finetune")
"""
from __future__ import annotations

import json

from app.errors import UsageError

DEVICE_HELP = ("where the model runs: auto (a CUDA GPU when there is one, else Apple's MPS, else the CPU), "
               "cpu, cuda, cuda:N or mps (default auto)")


def add_device_option(parser) -> None:
    parser.add_argument("--device", default="auto", metavar="DEVICE", help=DEVICE_HELP)


def recipe_with(recipe, overrides: str):
    """The recipe called `overrides` (models.recipes.NAMED), or a copy of `recipe` (a
    models.recipes.Recipe) with the fields of the JSON object `overrides` changed; UsageError
    for an unknown name or text that is not a JSON object, and unknown fields are refused by
    name (Recipe.from_dict)."""
    from models.config import ModelError
    from models.recipes import Recipe, named_recipe

    if not overrides.lstrip().startswith(("{", "[", '"')):
        try:
            return named_recipe(overrides.strip())
        except ModelError as error:
            raise UsageError(f"--recipe: {error}") from None
    try:
        changes = json.loads(overrides)
    except ValueError as error:
        raise UsageError(f"--recipe {overrides!r} is not JSON ({error}); write e.g. '{{\"lr\": 1e-4}}'") from None
    if not isinstance(changes, dict):
        raise UsageError(f"--recipe must be a JSON object of recipe fields, got {overrides!r}")
    return Recipe.from_dict({**recipe.to_dict(), **changes})
