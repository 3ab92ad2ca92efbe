"""The method classes are the library's registry: generated from it, and checked against it."""

from __future__ import annotations

import inspect
from typing import Any

import ephe
import numpy as np
import pytest
from ephe import _generate


def _registry() -> list[dict[str, Any]]:
    return ephe.methods()


def test_the_generated_classes_are_up_to_date() -> None:
    # The installed _methods.py is the committed one; it must be what the generator makes
    # of the installed library's registry (python -m ephe._generate PATH rewrites it).
    assert _generate.path().read_text(encoding="utf-8") == _generate.source()


@pytest.mark.parametrize("method", [m for m in ephe.methods() if m["name"] != "restarts"],
                         ids=lambda m: m["name"])  # fmt: skip
def test_each_class_signature_is_its_registry_entry(method: dict[str, Any]) -> None:
    cls = getattr(ephe, method["class"])
    assert cls.method == method["name"]
    params = inspect.signature(cls.__init__).parameters
    positional = [p.name for p in params.values() if p.kind is p.POSITIONAL_OR_KEYWORD][1:]
    assert positional == method["arguments"]
    keywords = {p.name for p in params.values() if p.kind is p.KEYWORD_ONLY}
    optional = {s["key"] for s in method["settings"] if not s["required"]}
    assert keywords == optional | {"episode_seed"}
    doc = inspect.getdoc(cls.__init__) or ""
    for s in method["settings"]:
        assert f"{s['key']}: " in doc, s["key"]


def test_restarts_takes_every_setting_of_the_registry() -> None:
    # Restarts is written by hand (its base is an optimizer); its keywords must still be
    # the registry's, with `from` spelled `start` (a Python keyword).
    entry = next(m for m in _registry() if m["name"] == "restarts")
    params = inspect.signature(ephe.Restarts.__init__).parameters
    keywords = {p.name for p in params.values() if p.kind is p.KEYWORD_ONLY}
    expected = {("start" if s["key"] == "from" else s["key"]) for s in entry["settings"]}
    assert keywords == (expected - {"base"}) | {"episode_seed"}


def test_none_gives_the_registry_default_and_the_default_is_what_a_run_gets() -> None:
    for method in _registry():
        if method["name"] == "restarts":
            continue
        cls = getattr(ephe, method["class"])
        args = {"initial_mean": np.zeros(2), "initial_std": 0.5, "learning_rate_mean": 0.1,
                "learning_rate_std": 0.1, "perturbation": 0.3, "learning_rate": 0.2}  # fmt: skip
        given = {a: args[a] for a in method["arguments"]}
        plain = cls(**given)
        explicit = cls(
            **given,
            **{
                s["key"]: s["default"]
                for s in method["settings"]
                if not s["required"] and s["default"] is not None
            },
        )
        assert plain.config == explicit.config, method["name"]


def test_a_misspelt_setting_is_refused_by_python() -> None:
    with pytest.raises(TypeError, match="elit"):
        ephe.EPHE(np.zeros(2), 1.0, elit=3)  # type: ignore[call-arg]


def test_full_covariance_reports_say_so() -> None:
    opt = ephe.EPHEFull(np.zeros(2), 1.0, population=4, elite=2)
    opt.ask()
    report = opt.tell([1.0, 2.0, 3.0, 4.0])
    assert report.details["method"] == "ephe_full"
