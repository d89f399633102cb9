"""``options_from``: a pydantic model's fields become a command's typer options, each declared once."""

from __future__ import annotations

from typing import Literal

import typer
from pydantic import BaseModel, ConfigDict, Field
from typer.testing import CliRunner

from lidarodom.cli.model_options import build, options_from


class Knobs(BaseModel):
    model_config = ConfigDict(extra="forbid")

    speed_kmh: float = Field(50.0, ge=0, le=250, description="Speed [km/h] of the drive.")
    lanes: int = Field(2, ge=1, description="Lanes of the road.")
    lights: bool = Field(True, description="Switch the lights on.")
    loud: bool = Field(False, description="Honk at every turn.")
    road: Literal["urban", "rural"] = Field("urban", description="Kind of road.")
    name: str | None = Field(None, description="A name for the drive.")


def make_app() -> tuple[typer.Typer, list]:
    app, seen = typer.Typer(rich_markup_mode="rich"), []

    @app.command()
    @options_from(Knobs, exclude=("name",), flags={"speed_kmh": "--speed"}, plain=("loud",), short={"lanes": "-l"})
    def drive(where: str = typer.Argument(..., help="Where to drive."), **knobs) -> None:
        """Drive somewhere.

        Example:

            drive home --speed 30
        """
        seen.append((where, build(Knobs, {"speed_kmh": "--speed"}, **knobs)))

    @app.command()
    def other() -> None:  # a second command: typer then names the first one
        pass

    return app, seen


def test_defaults_come_from_the_model() -> None:
    app, seen = make_app()
    result = CliRunner().invoke(app, ["drive", "home"])
    assert result.exit_code == 0, result.output
    assert seen == [("home", Knobs())]


def test_flags_short_names_and_bool_forms() -> None:
    app, seen = make_app()
    args = ["drive", "away", "--speed", "30", "-l", "3", "--no-lights", "--loud", "--road", "rural"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert seen == [("away", Knobs(speed_kmh=30, lanes=3, lights=False, loud=True, road="rural"))]
    assert CliRunner().invoke(app, ["drive", "x", "--no-loud"]).exit_code == 2  # a plain flag has no --no- form
    assert CliRunner().invoke(app, ["drive", "x", "--name", "n"]).exit_code == 2  # excluded


def test_help_is_the_description_with_the_range_and_default() -> None:
    app, _ = make_app()
    result = CliRunner().invoke(app, ["drive", "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert "Speed [km/h] of the drive." in result.output  # the brackets escaped for Rich, shown as written
    assert "0<=x<=250" in result.output and "x>=1" in result.output and "[default: 50.0]" in result.output
    assert "--lights" in result.output and "--no-lights" in result.output and "Example" in result.output


def test_a_value_out_of_range_or_refused_is_a_usage_error() -> None:
    app, seen = make_app()
    assert CliRunner().invoke(app, ["drive", "x", "--speed", "300"]).exit_code == 2  # typer's range (le=250)
    assert CliRunner().invoke(app, ["drive", "x", "--lanes", "0"]).exit_code == 2  # ge=1
    result = CliRunner().invoke(app, ["drive", "x", "--road", "sea"])  # the model refuses it
    assert result.exit_code == 2 and "--road:" in result.output
    assert seen == []


def test_stacked_decorators_hand_over_one_dict_each() -> None:
    class Extra(BaseModel):
        tag: str = Field("t", description="A tag.")

    app, seen = typer.Typer(), []

    @app.command()
    @options_from(Extra, into="extra")
    @options_from(Knobs, only=("lanes",))
    def run(extra: dict = None, **knobs) -> None:
        seen.append((extra, knobs))

    @app.command()
    def other() -> None:
        pass

    result = CliRunner().invoke(app, ["run", "--tag", "x", "--lanes", "4"])
    assert result.exit_code == 0, result.output
    assert seen == [({"tag": "x"}, {"lanes": 4})]
