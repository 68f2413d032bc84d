"""The localization methods a robot can fly, registered by name (docs/architecture.md, §2).

A method is one module with a subclass of ``swarm.methods.base.Method``; registering it makes it
a value of the mission's ``method`` key in both runtimes. The built-in methods are registered
here; a method of another package is one entry point of the group ``gsl_swarm.methods`` in that
package's metadata (``[project.entry-points."gsl_swarm.methods"] my-method = "pkg.module:Class"``),
found in every process of a run the first time a method is looked up, or registered in process with
:func:`register`. The order is the order of tables and figures: the paper's two methods first,
then the field's baselines, then the entry points'.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from swarm.errors import ConfigError, UnknownNameError
from swarm.methods.base import Method
from swarm.methods.belief_sharing import BeliefSharing
from swarm.methods.infotaxis import Infotaxis
from swarm.methods.measurement_aggregation import MeasurementAggregation
from swarm.methods.surge_cast import SurgeCast

_REGISTRY: dict[str, type[Method]] = {}


def register(cls: type[Method]) -> type[Method]:
    """Make ``cls`` flyable under ``cls.name`` (usable as a class decorator); a name is taken once."""
    if not isinstance(cls, type) or not issubclass(cls, Method):
        raise TypeError(f"a method is a subclass of swarm.methods.base.Method, got {cls!r}")
    known = _REGISTRY.get(cls.name)
    if known is not None and known is not cls:
        raise ValueError(f"method {cls.name!r} is already registered ({known.__module__}.{known.__qualname__})")
    _REGISTRY[cls.name] = cls
    return cls


def unregister(name: str) -> None:
    """Take a registered method out again (a test's own method)."""
    _REGISTRY.pop(name, None)


for _cls in (BeliefSharing, MeasurementAggregation, SurgeCast, Infotaxis):
    register(_cls)


ENTRY_POINT_GROUP = "gsl_swarm.methods"
_discovered = False


def discover() -> tuple[str, ...]:
    """Register the methods installed packages declare as entry points of ``ENTRY_POINT_GROUP``
    (again: a package put on the path after the first look-up); the names it registered. An entry
    point that does not load, or names another method than its own, is a ConfigError naming it."""
    global _discovered
    _discovered = True
    found = []
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name):
        where = f"entry point {ep.name} = {ep.value}"
        try:
            cls = ep.load()
        except Exception as exc:  # noqa: BLE001 - a broken plug-in is named, whatever it raised
            raise ConfigError(where, ENTRY_POINT_GROUP, f"does not load ({type(exc).__name__}: {exc})") from None
        if not isinstance(cls, type) or not issubclass(cls, Method) or getattr(cls, "name", None) != ep.name:
            raise ConfigError(
                where, ENTRY_POINT_GROUP, "must name a swarm.methods.base.Method whose name is the entry's"
            )
        register(cls)
        found.append(cls.name)
    return tuple(found)


def method_names() -> tuple[str, ...]:
    """Every registered method's name, in registration order."""
    if not _discovered:
        discover()
    return tuple(_REGISTRY)


def paper_methods() -> tuple[str, ...]:
    """The paper's two methods (``gsl-bench``'s default design)."""
    return tuple(name for name in method_names() if _REGISTRY[name].paper)


def method_class(name: str) -> type[Method]:
    """The method registered as ``name`` (an UnknownNameError lists the known ones)."""
    if name not in _REGISTRY and not _discovered:
        discover()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise UnknownNameError("method", name, method_names()) from None


BELIEF_SHARING = BeliefSharing.name
MEASUREMENT_AGGREGATION = MeasurementAggregation.name
SURGE_CAST = SurgeCast.name
INFOTAXIS = Infotaxis.name
