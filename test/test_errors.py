"""One root for every error hydroarm raises (issue 16 item 5): each package keeps its own error
classes, and every one of them is a HydroarmError, so a caller catches everything with one
`except HydroarmError`; refused inputs are InputRejected, unusable arguments InvalidArgument."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

from hydroarm_base.errors import HydroarmError, InputRejected, InvalidArgument

PACKAGES = ("hydroarm_base", "hydroarm_msgs_py", "hydroarm_control", "hydroarm_link",
            "hydroarm_sim")


def _modules() -> list[str]:
    names = []
    for pkg in PACKAGES:
        mod = importlib.import_module(pkg)
        names.append(pkg)
        for info in pkgutil.walk_packages(mod.__path__, prefix=f"{pkg}."):
            if info.name.endswith("__main__"):
                continue
            names.append(info.name)
    return names


def _errors() -> list[type[BaseException]]:
    found = []
    for name in _modules():
        module = importlib.import_module(name)
        for _, cls in inspect.getmembers(module, inspect.isclass):
            # (a private class, `_QPFailure`, is a module's internal signal, caught inside it)
            if issubclass(cls, BaseException) and cls.__module__ == name and \
                    not cls.__name__.startswith("_"):
                found.append(cls)
    return found


def test_every_error_class_of_the_packages_is_under_the_one_root() -> None:
    errors = _errors()
    assert len(errors) >= 30  # the walk really saw the packages' error modules
    stray = [f"{c.__module__}.{c.__qualname__}" for c in errors
             if not issubclass(c, HydroarmError)]
    assert not stray, f"error classes outside HydroarmError: {stray}"


@pytest.mark.parametrize(("path", "base"), [
    ("hydroarm_msgs_py.convert.ConversionError", InputRejected),
    ("hydroarm_control.chain.errors.StampError", InputRejected),
    ("hydroarm_control.safety.errors.EnvelopeViolation", InputRejected),
    ("hydroarm_control.chain.errors.SettingsError", InvalidArgument),
    ("hydroarm_control.resolution.errors.ResolutionArgumentError", InvalidArgument),
    ("hydroarm_sim.errors.SimArgumentError", InvalidArgument),
    ("hydroarm_link.errors.LinkArgumentError", InvalidArgument),
    ("hydroarm_control.bags.errors.MetricInputError", InvalidArgument),
    ("hydroarm_control.nodes.parameters.ParameterError", HydroarmError),
])
def test_each_package_error_has_its_kind(path: str, base: type[BaseException]) -> None:
    module, name = path.rsplit(".", 1)
    assert issubclass(getattr(importlib.import_module(module), name), base)
