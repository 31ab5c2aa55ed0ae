"""numpydoc on the public API of the core (issue 16 item 5).

Every function and class named in ``__all__`` of the modules below (defined there), and
every public method of those classes (own or inherited from a class of these modules),
has a "Parameters" section when it takes arguments and a "Returns" (or "Yields")
section when it returns something other than None; the ``>>>`` examples of these
modules run and print what they show.
"""
from __future__ import annotations

import ast
import doctest
import importlib
import inspect
import re
import textwrap

import pytest

MODULES = [
    "sbcontrol_core.base",
    "sbcontrol_core.loop",
    "sbcontrol_core.sampling",
    "sbcontrol_core.state",
    "sbcontrol_core.linalg",
    "sbcontrol_core.generated",
    "sbcontrol_core.examples",
    "sbcontrol_core.examples.automatica2023",
    "sbcontrol_core.examples.automatica2023_regulation",
    "sbcontrol_core.examples.csl2024",
    "sbcontrol_core.examples.parabolic_linear",
    "sbcontrol_core.examples.rd_dirichlet",
    "sbcontrol_core.examples.rope_transport",
    "sbcontrol_core.parabolic.system",
    "sbcontrol_core.parabolic.plant",
    "sbcontrol_core.parabolic.kernel",
    "sbcontrol_core.parabolic.controller",
    "sbcontrol_core.parabolic.linear",
    "sbcontrol_core.parabolic.flat",
    "sbcontrol_core.parabolic.reference",
    "sbcontrol_core.parabolic.taylor",
    "sbcontrol_core.parabolic.taylor_code",
    "sbcontrol_core.hyperbolic.system",
    "sbcontrol_core.hyperbolic.plant",
    "sbcontrol_core.hyperbolic.kernel",
    "sbcontrol_core.hyperbolic.blocks",
    "sbcontrol_core.hyperbolic.controller",
    "sbcontrol_core.hyperbolic.predictor",
    "sbcontrol_core.hyperbolic.signal_model",
    "sbcontrol_core.hyperbolic.reference",
    "sbcontrol_core.hyperbolic.ropes",
    "sbcontrol_core.hyperbolic.observer",
    "sbcontrol_core.hyperbolic.observer_kernel",
    "sbcontrol_core.hyperbolic.regulator",
    "sbcontrol_core.hyperbolic.specialise",
    "sbcontrol_core.hyperbolic.tables",
]

# Exempt, each for a stated reason (keep this short).
ALLOW = {
    # returns None: ``return self._step_poly(...)`` only delegates (the AST sees a value)
    "sbcontrol_core.parabolic.plant.ParabolicPlant.step",
}


def _section(doc, name):
    return re.search(rf"^\s*{name}\s*\n\s*-{{3,}}\s*$", doc or "", re.M) is not None


def _takes_arguments(func, method):
    try:
        params = list(inspect.signature(func).parameters.values())
    except (TypeError, ValueError):
        return False
    if method and params and params[0].name in ("self", "cls"):
        params = params[1:]
    return bool(params)


def _returns_value(func):
    """A return annotation other than None, or (without one) a ``return <value>``."""
    ann = inspect.signature(func).return_annotation
    if ann is not inspect.Signature.empty:
        return ann not in (None, "None")
    tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    body = tree.body[0]
    for node in ast.walk(body):
        if node is not body and isinstance(node, (ast.FunctionDef, ast.Lambda)):
            continue
        if isinstance(node, (ast.Yield, ast.YieldFrom)):
            return True
        if isinstance(node, ast.Return) and node.value is not None and not (
                isinstance(node.value, ast.Constant) and node.value.value is None):
            return True
    return False


def _own_init_takes_arguments(cls, modules):
    """The class is constructed with arguments defined in these modules (its own or a
    covered base's ``__init__``, or dataclass fields); an exception or ABC inheriting
    ``__init__`` from outside (Exception, object, Protocol) is constructed as its base."""
    for klass in cls.__mro__:
        if "__init__" in vars(klass):
            init = vars(klass)["__init__"]
            if klass.__module__ not in modules or getattr(init, "__module__", None) not in modules:
                return False      # e.g. typing.Protocol's placeholder __init__
            return _takes_arguments(init, method=True)
    return False


def _definitions():
    for modname in MODULES:
        mod = importlib.import_module(modname)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if getattr(obj, "__module__", None) != modname:
                continue          # a constant, or re-exported from its own module
            if inspect.isfunction(obj):
                yield f"{modname}.{name}", obj, _takes_arguments(obj, False), _returns_value(obj)
            elif inspect.isclass(obj):
                yield (f"{modname}.{name}", obj, _own_init_takes_arguments(obj, MODULES),
                       False)
                seen = set()
                for klass in obj.__mro__:
                    if klass.__module__ not in MODULES:
                        continue
                    for mname, member in vars(klass).items():
                        if mname.startswith("_") or mname in seen:
                            continue
                        seen.add(mname)
                        func = member.__func__ if isinstance(member, (staticmethod,
                                                                      classmethod)) else member
                        if not inspect.isfunction(func):
                            continue      # properties are documented as attributes
                        yield (f"{modname}.{name}.{mname}", func,
                               _takes_arguments(func, not isinstance(member, staticmethod)),
                               _returns_value(func))


def test_public_definitions_have_parameters_and_returns_sections():
    missing = []
    count = 0
    for qualname, obj, needs_params, needs_returns in _definitions():
        count += 1
        doc = inspect.getdoc(obj) if not inspect.isclass(obj) else obj.__doc__
        lacks = []
        # a dataclass of plain data lists its fields as Attributes (PlantOutputs)
        if needs_params and not (_section(doc, "Parameters") or (
                inspect.isclass(obj) and hasattr(obj, "__dataclass_fields__")
                and _section(doc, "Attributes"))):
            lacks.append("Parameters")
        if needs_returns and not (_section(doc, "Returns") or _section(doc, "Yields")):
            lacks.append("Returns")
        if lacks and qualname not in ALLOW:
            missing.append(f"{qualname}: {', '.join(lacks)}")
    assert count > 250, count      # the walk found the API (not an empty module list)
    assert not missing, "\n".join(missing)


def test_allow_list_is_not_stale():
    names = {q for q, *_ in _definitions()}
    assert not set(ALLOW) - names, set(ALLOW) - names


@pytest.mark.parametrize("modname", MODULES)
def test_docstring_examples_run(modname):
    mod = importlib.import_module(modname)
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed"
