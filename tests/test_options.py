"""One declaration per operation: the library declares each operation's options and their
vocabularies (``DesignConfig``, ``StudyConfig``, the public functions' keywords,
:mod:`pidpole_core.choices`); the command line and the service's requests offer the same names,
defaults and choices. Each test fails when one face gains an option, a default or a choice
that the others lack."""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import types
import typing
from typing import Any, Literal, get_args, get_origin

import pytest
from pydantic import BaseModel

from pidpole.api import schemas as api_schemas
from pidpole.services import schemas
from pidpole_core import choices
from pidpole_core.cli import build_parser
from pidpole_core.implement.forms import convert
from pidpole_core.plants.identification import identify
from pidpole_core.studies.runner import StudyConfig
from pidpole_core.tuning.pipeline import design
from pidpole_core.tuning.pipeline.config import METHOD_OPTIONS, DesignConfig
from pidpole_core.tuning.sampling import PRESETS


def _command(name: str) -> argparse.ArgumentParser:
    parser, _sub = build_parser(plugins=False)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def _dests(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {a.dest: a for a in parser._actions if a.option_strings and a.dest != "help"}


def _literal(annotation: Any) -> tuple[Any, ...]:
    """The values of the ``Literal`` inside ``annotation`` (through Optional, list, Annotated)."""
    if get_origin(annotation) is Literal:
        return get_args(annotation)
    for arg in get_args(annotation):
        if isinstance(arg, type) and not get_args(arg) and arg is not type(None):
            continue
        found = _literal(arg)
        if found:
            return found
    return ()


def _field_choices(model: type[BaseModel], name: str) -> tuple[Any, ...]:
    return _literal(model.model_fields[name].annotation)


def _defaults(cls: Any) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


def _norm(value: Any) -> Any:
    return tuple(value) if isinstance(value, (list, tuple)) else value


# --- vocabularies -----------------------------------------------------------------------------

VOCABULARIES = [
    (schemas.JobIn, "preset", choices.PRESET_NAMES),
    (schemas.JobIn, "stability", choices.STABILITY_MODES),
    (schemas.JobIn, "formulas", choices.FORMULAS),
    (schemas.JobIn, "pole_types", choices.POLE_TYPES),
    (schemas.JobIn, "box_scale", choices.BOX_SCALES),
    (schemas.StudyIn, "preset", choices.PRESET_NAMES),
    (schemas.StudyIn, "formulas", choices.FORMULAS),
    (schemas.StudyIn, "pole_types", choices.POLE_TYPES),
    (schemas.StudyIn, "rule_scaling", choices.SCALINGS),
    (api_schemas.IdentifyIn, "structure", choices.STRUCTURES),
    (api_schemas.ConvertIn, "discretization", choices.DISCRETIZATIONS),
    (api_schemas.ConvertIn, "units", choices.TIME_UNITS),
    (api_schemas.RulesFitIn, "scaling", choices.SCALINGS),
    (api_schemas.RulesFitIn, "terms", choices.TERM_CHOICES),
    (api_schemas.PointsPage, "pole_type", choices.POLE_TYPES),
]


@pytest.mark.parametrize(("model", "field", "vocabulary"), VOCABULARIES)
def test_every_request_field_offers_the_librarys_vocabulary(model, field, vocabulary):
    assert set(_field_choices(model, field)) == set(vocabulary)


CLI_VOCABULARIES = [
    ("design", "preset", choices.PRESET_NAMES),
    ("design", "stability", choices.STABILITY_MODES),
    ("design", "formulas", choices.FORMULAS),
    ("design", "box_scale", choices.BOX_SCALES),
    ("study", "preset", choices.PRESET_NAMES),
    ("study", "rule_scaling", choices.SCALINGS),
    ("identify", "structure", choices.STRUCTURES),
    ("convert", "discretization", choices.DISCRETIZATIONS),
    ("convert", "units", choices.TIME_UNITS),
    ("fit-rules", "scaling", choices.SCALINGS),
    ("fit-rules", "terms", choices.TERM_CHOICES),
    ("plot", "anti_windup", choices.ANTI_WINDUP),
]


@pytest.mark.parametrize(("command", "dest", "vocabulary"), CLI_VOCABULARIES)
def test_every_flag_offers_the_librarys_vocabulary(command, dest, vocabulary):
    assert tuple(_dests(_command(command))[dest].choices or ()) == tuple(vocabulary)


def test_the_presets_are_the_named_boxes():
    assert tuple(PRESETS) == choices.PRESET_NAMES


def test_the_vocabulary_reader_sees_a_literal_inside_an_optional_list():
    # a negative control for _literal: it must not pass vacuously
    assert _literal(typing.Optional[list[Literal["a", "b"]]]) == ("a", "b")  # noqa: UP045
    assert _literal(int | None) == ()
    assert isinstance(int | None, types.UnionType)


# --- the design -------------------------------------------------------------------------------

#: what a design takes besides its method's options: the plant, the budget, the box
DESIGN_INPUTS_CLI = {"plant", "model", "K", "L", "T", "zeta_ol", "samples", "seed", "preset"}
#: what the command line takes of the plant beyond its parameters, and the request's plant too
PLANT_OPTIONS = {"min_delay"}
DESIGN_BOX_CLI = {"m", "zeta_cl", "omega_cl"}
#: how the command line runs and prints it (never a change of the result)
DESIGN_RUN_CLI = {"shards", "threads", "json", "no_progress"}


def test_the_design_options_are_declared_once_and_offered_everywhere():
    cli = set(_dests(_command("design")))
    assert set(METHOD_OPTIONS) <= cli
    assert cli - set(METHOD_OPTIONS) == (
        DESIGN_INPUTS_CLI | DESIGN_BOX_CLI | DESIGN_RUN_CLI | PLANT_OPTIONS
    )
    assert PLANT_OPTIONS <= set(schemas.PlantIn.model_fields)
    http = set(schemas.JobIn.model_fields)
    assert set(METHOD_OPTIONS) <= http
    assert http - set(METHOD_OPTIONS) == {"plant", "samples", "seed", "design_space", "preset"}
    params = set(inspect.signature(design).parameters)
    assert set(METHOD_OPTIONS) <= params


def test_the_design_defaults_agree_on_every_face():
    declared = _defaults(DesignConfig)
    cli = _dests(_command("design"))
    http = schemas.JobIn.model_fields
    signature = inspect.signature(design).parameters
    for name in METHOD_OPTIONS:
        expected = _norm(declared[name])
        # --box-scale's default depends on the plant's source (plant for --model)
        if name != "box_scale":
            assert _norm(cli[name].default) == expected, name
        field = http[name]
        default = field.default_factory() if field.default_factory else field.default  # type: ignore[call-arg]
        assert _norm(default) == expected, name
        assert _norm(signature[name].default) == expected, name
    assert cli["samples"].default == http["samples"].default == 100_000
    assert cli["preset"].default == http["preset"].default == "stated"


def test_the_job_request_gives_the_library_exactly_its_options():
    job = schemas.JobIn.model_validate({"plant": {"name": "G5"}})
    assert set(job.method_options()) == set(METHOD_OPTIONS)


# --- the study --------------------------------------------------------------------------------


def test_the_study_options_are_the_study_configs():
    declared = {f.name for f in dataclasses.fields(StudyConfig)} - {"plants"}
    http = set(schemas.StudyIn.model_fields) - {"plants", "report"}  # report: the HTML page
    assert http == declared
    cli = set(_dests(_command("study")))
    # the command line says --no-cost, and --report DIR writes the page where the user says
    assert declared - {"cost"} <= cli
    assert {"no_cost", "report"} <= cli
    assert set(schemas.STUDY_METHOD_OPTIONS) <= set(METHOD_OPTIONS)
    assert set(schemas.STUDY_METHOD_OPTIONS) <= declared


# --- identification and conversion -----------------------------------------------------------


def _keywords(fn: Any) -> set[str]:
    return {n for n, p in inspect.signature(fn).parameters.items() if p.kind is p.KEYWORD_ONLY}


def test_identify_takes_the_same_options_everywhere():
    keywords = _keywords(identify)
    assert keywords <= set(api_schemas.IdentifyIn.model_fields)
    assert keywords <= set(_dests(_command("identify")))


#: the library's convert() spells the filter, the sample time and the method as the control
#: literature does (N, Tf, Ts, method); the request and the flags spell them as options
CONVERT_NAMES = {"N": "filter_n", "Tf": "filter_tf", "Ts": "ts", "method": "discretization"}


def test_convert_takes_the_same_options_everywhere():
    keywords = {CONVERT_NAMES.get(k, k) for k in _keywords(convert)}
    http = set(api_schemas.ConvertIn.model_fields) - {"gains"}
    cli = set(_dests(_command("convert"))) - {"gains", "json"}
    assert keywords == http == cli


def test_export_takes_the_same_options_everywhere():
    from pidpole_core.implement.export import DiscretePid, export_code

    # the controller's options and the code's (its name, the header's units); the plant and
    # the command the header names come from the caller
    code = _keywords(export_code) - {"plant", "command", "notes"}
    keywords = {CONVERT_NAMES.get(k, k) for k in _keywords(DiscretePid.design)} | code
    http = set(api_schemas.ExportIn.model_fields) - {"gains", "format", "plant"}
    cli = set(_dests(_command("export"))) - {"gains", "format", "from_design", "pole_type",
                                               "output", "simulate", "plant", "model"}  # fmt: skip
    assert keywords == http == cli
    choices_cli = {a.dest: a.choices for a in _command("export")._actions if a.choices}
    assert tuple(choices_cli["anti_windup"]) == choices.ANTI_WINDUP
    assert tuple(choices_cli["discretization"]) == choices.DISCRETIZATIONS


def test_the_log_readers_options_are_offered_by_the_command_and_the_route():
    import inspect as _inspect

    from pidpole.api.routes.identify import identify_model
    from pidpole_core.plants.logs import READER_OPTIONS, parse_log

    assert set(READER_OPTIONS) == _keywords(parse_log)
    assert set(READER_OPTIONS) <= set(_dests(_command("identify")))
    assert set(READER_OPTIONS) <= set(_inspect.signature(identify_model).parameters)
