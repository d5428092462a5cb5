"""Plan options, declared once: name, type, default, range or choices, unit, one-line doc.

Each field of :class:`PlanOptions` carries its :class:`Option` (see :func:`option`), and everything else is
derived from those declarations: the checks run when a ``PlanOptions`` is made, the ROS parameters and
their descriptors (:mod:`formclosure_ros.ros.parameters`), the flags of ``formclosure-plan``
(:mod:`formclosure_ros.cli.plan`) and the README's parameter table (:func:`markdown_table`).  One name
per option everywhere (the ROS spelling); older names stay accepted as aliases.

The defaults are what a user wants: the adaptive search, restarts on, and the torque scale ``0`` (auto,
``1 / L``) that makes results independent of the mesh's units.  The paper's own settings are the preset
``paper`` (:meth:`PlanOptions.preset`, ``formclosure-plan --preset paper``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from formclosure_ros.common.exceptions import InvalidInputError

METHODS = ("adaptive", "paper")
CONSTRAINT11_READINGS = ("progress", "literal")


class Floats(tuple):
    """The default of an option that is an array of floats (a plain tuple is an array of integers)."""


class Strings(tuple):
    """The default of an option that is an array of strings (names)."""


@dataclass(frozen=True)
class Option:
    """The declaration of one option (or node parameter).

    Attributes
    ----------
    name
        The one name: library field, ROS parameter, and CLI flag with ``-`` for ``_``.
    default
        Default value; its Python type is the option's type (a tuple is an integer array, :class:`Floats`
        an array of floats).
    doc
        One line for descriptors, ``--help`` and the README.
    unit
        Unit of a number, if it has one.
    low, high
        Inclusive bounds of a number (``None``: unbounded); ``low_open`` makes ``low`` exclusive.
    choices
        The allowed strings of a string option.
    aliases
        Older names still accepted (CLI flags and :meth:`PlanOptions.from_mapping`).
    auto
        Meaning of the value 0 when it stands for "chosen automatically" (the string ``"auto"`` is then
        accepted for 0 too).
    cli
        How the CLI takes it: ``""`` for the flag ``--name``, ``None`` for not at all, else the text shown.
    allowed
        The allowed values in words, where the type and range do not say it all (checked elsewhere).
    """

    name: str
    default: Any
    doc: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    aliases: tuple[str, ...] = ()
    auto: str = ""
    cli: str | None = ""
    allowed: str = ""

    @property
    def type(self) -> type:
        return type(self.default)

    @property
    def flags(self) -> list[str]:
        """The CLI flags, the canonical one first (empty when not on the CLI)."""
        if self.cli != "":
            return []
        return ["--" + n.replace("_", "-") for n in (self.name, *self.aliases)]

    def range_text(self) -> str:
        """The allowed values, as the README and ``ros2 param describe`` show them."""
        if self.allowed:
            return self.allowed
        if self.choices:
            return "one of " + ", ".join(self.choices)
        if self.type is bool:
            return "true or false"
        if self.type is tuple:
            return "integers >= 0"
        if self.type is Floats:
            return "finite numbers"
        if self.type is Strings:
            return "non-empty strings"
        if self.type is str:
            return "not empty"

        def number(x) -> str:
            return str(int(x)) if self.type is int else f"{x:g}"
        low = "-inf" if self.low is None else number(self.low)
        high = "inf" if self.high is None else number(self.high)
        text = f"{'(' if self.low_open else '['}{low}, {high}{']' if self.high is not None else ')'}"
        return text + (f"; 0 = {self.auto}" if self.auto else "")

    def check(self, value: Any) -> Any:
        """``value`` as this option's type, or InvalidInputError naming the option and its range."""
        try:
            return self._checked(value)
        except (TypeError, ValueError, OverflowError):  # a huge int, a ragged array, ...
            pass
        raise InvalidInputError(f"{self.name} must be {self._expected()}, got {value!r}")

    def _checked(self, value: Any) -> Any:
        if self.type is bool:
            if isinstance(value, (bool, np.bool_)):
                return bool(value)
        elif self.type is int:
            if is_integer(value) and self._in_range(value):
                return int(value)
        elif self.type is float:
            if self.auto and value == "auto":
                return 0.0
            if _is_number(value) and math.isfinite(value) and self._in_range(value):
                return float(value)
        elif self.type is tuple:
            if not isinstance(value, (str, bytes)) and np.ndim(value) == 1 \
                    and all(is_integer(i) and i >= 0 for i in value):
                return tuple(int(i) for i in value)
        elif self.type is Floats:
            if not isinstance(value, (str, bytes)) and np.ndim(value) == 1 and len(value) \
                    and all(_is_number(x) and math.isfinite(x) and self._in_range(x) for x in value):
                return Floats(float(x) for x in value)
        elif self.type is Strings:
            if not isinstance(value, (str, bytes)) and all(isinstance(x, str) and x for x in value):
                return Strings(value)
        elif isinstance(value, str) and (value or self.default == "") and \
                (not self.choices or value in self.choices):
            return value
        raise ValueError(value)

    def _in_range(self, value) -> bool:
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or value <= self.high

    def _expected(self) -> str:
        kind = {bool: "true or false", int: "an integer in ", float: "a finite number in ",
                tuple: "a list of integers >= 0", Floats: f"a list of {self.range_text()}",
                Strings: "a list of non-empty strings",
                str: "a non-empty string"}[self.type]
        if self.choices:
            return "one of " + ", ".join(self.choices)
        if self.type in (int, float):
            return kind + self.range_text()
        return kind


def is_integer(x) -> bool:
    """An int or numpy integer, not a bool."""
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def option(default, doc: str, **declaration):
    """A dataclass field carrying its :class:`Option` (the name is filled in from the field)."""
    return field(default=default, metadata={"option": dict(default=default, doc=doc, **declaration)})


def declared_options(cls) -> tuple[Option, ...]:
    """The :class:`Option` of every field of a dataclass declared with :func:`option`, in order."""
    return tuple(Option(name=f.name, **f.metadata["option"]) for f in dataclasses.fields(cls)
                 if "option" in f.metadata)


@dataclass(frozen=True)
class PlanOptions:
    """Parameters of a plan; checked when made (an unusable value raises InvalidInputError).

    Every field is declared once, with its range, unit and doc (``PLAN_OPTIONS``); the README's parameter
    table shows them.  ``dataclasses.replace`` checks the new values too.
    """

    friction_coefficient: float = option(
        0.1, "Coulomb friction coefficient mu at the contacts.", low=0.0, low_open=True, high=10.0,
        aliases=("mu",))
    cone_edges: int = option(8, "Edges m of the linearized friction cone (eq. 1).", low=3, high=256)
    step_size: float = option(
        0.5, "Step alpha of eq. (9) along the unit facet normal e; the initial step of the adaptive search.",
        unit="wrench space", low=0.0, low_open=True)
    max_iterations: int = option(
        100, "Search steps allowed per start (0: test the initial grasp only).", low=0, high=1_000_000)
    max_planning_time: float = option(
        5.0, "Wall-clock limit of one plan (all starts and face sets).", unit="s", low=0.0, low_open=True,
        high=3600.0, aliases=("max_time",))
    torque_scale: float = option(
        0.0, "Torque scale lambda multiplying torques; 1 reproduces the paper.", unit="1/length", low=0.0,
        auto="auto: 1 / characteristic length, unit invariant")
    search_method: str = option(
        "adaptive", "Search: adaptive (a step is kept only if |PO| - |PQ| decreases) or the paper's fixed "
        "step.", choices=METHODS, aliases=("method",))
    constraint11: str = option(
        "progress", "Reading of constraint (11): each wrench moves at < 90 deg to e (progress), or as "
        "printed (literal).", choices=CONSTRAINT11_READINGS)
    max_restarts: int = option(
        8, "Further starts from other initial grasps after a failed one (all within the time limit).",
        low=0, high=1_000_000,
        aliases=("restarts",))
    seed: int = option(0, "Seed of the restarts' random grasps and of refinement: the same request "
                       "gives the same answer.", low=0, high=2 ** 32 - 1)
    stall_window: int = option(
        12, "Steps without a new best |PO| - |PQ| after which a start stops (stagnation, oscillation).",
        low=2, high=10_000)
    boundary_tol: float = option(
        1e-6, "Relative tolerance of |PO| / |PQ| around 1 inside which closure is not claimed.",
        low=0.0, low_open=True, high=0.1)
    certificates: bool = option(
        True, "Run the infeasibility certificates when the first initial grasp is not form closure.")
    refine_evaluations: int = option(
        0, "After form closure, epsilon evaluations to raise the grasp's quality (0: the first "
        "form-closure grasp).", low=0, high=100_000, aliases=("refine",))
    ascent_patience: int = option(
        32, "With automatic faces, epsilon ascents over the surface in a row that may end without a better "
        "grasp before the plan stops (0: no ascent); the ascents run within max_planning_time.", low=0,
        high=1_000_000)
    edge_margin: float = option(
        0.001, "A contact this near an edge between triangles of other normals is held to the friction "
        "cones of all of them (with automatic faces); it never sits on an edge sharper than its cone.",
        unit="characteristic length", low=0.0, high=0.1)
    finger_count: int = option(
        4, "Fingers when the faces are chosen automatically.", low=3, high=32, aliases=("fingers",))
    max_fingers: int = option(
        32, "Most fingers (faces) one plan accepts, checked before any work.", low=3, high=1000)
    max_wrenches: int = option(
        128, "Largest set of primitive wrenches (fingers x cone edges) a plan accepts: it bounds the 6-D "
        "hull behind epsilon, which grows faster than the wrenches and is not interruptible.", low=3,
        high=100_000)
    min_contact_distance: float = option(
        0.02, "Smallest distance between two contacts, as a fraction of the characteristic length; a "
        "form-closure grasp with two contacts closer is not returned.", unit="characteristic length",
        low=0.0, high=1.0)
    max_grasps: int = option(
        1, "Ranked form-closure grasps wanted, best epsilon first: distinct face sets, or contacts farther "
        "apart than min_contact_distance.", low=1, high=100, aliases=("grasps",))
    fingertip_radius: float = option(
        0.0, "Radius of a spherical fingertip: a fingertip pose is its centre, this far along the outward "
        "normal from the contact (the closure test uses the contact).", unit="mesh units (m)", low=0.0)
    approach_distance: float = option(
        0.0, "Length of each fingertip's straight approach along its contact's outward normal: the sphere "
        "swept along it must meet neither the object nor the scene.", unit="mesh units (m)", low=0.0)
    min_clearance: float = option(
        0.0, "Clearance of the fingertip's sphere and approach from the object (away from the contact) "
        "and the scene; a contact is at least this (and 1% of the characteristic length) above a support "
        "plane.", unit="mesh units (m)", low=0.0)

    def __post_init__(self) -> None:
        for opt in PLAN_OPTIONS:
            object.__setattr__(self, opt.name, opt.check(getattr(self, opt.name)))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], base: "PlanOptions | None" = None) -> "PlanOptions":
        """Options from ``{name or alias: value}`` over ``base`` (the defaults); unknown names are refused."""
        changes = {}
        for key, value in values.items():
            if key not in _BY_NAME:
                raise InvalidInputError(f"unknown option {key!r}")
            name = _BY_NAME[key].name
            if name in changes:
                raise InvalidInputError(f"option {name} given twice (as {key!r} and under another name)")
            changes[name] = value
        return dataclasses.replace(base or cls(), **changes)

    @classmethod
    def preset(cls, name: str, **overrides) -> "PlanOptions":
        """A named preset (see ``PRESETS``), with ``overrides`` on top."""
        if name not in PRESETS:
            raise InvalidInputError(f"unknown preset {name!r}: use one of {', '.join(PRESETS)}")
        return cls.from_mapping({**PRESETS[name], **overrides})

    def check_wrench_count(self, fingers: int) -> None:
        """Refuse more than ``max_fingers`` fingers or ``max_wrenches`` wrenches, before any work."""
        if fingers > self.max_fingers:
            raise InvalidInputError(f"{fingers} fingers, more than max_fingers = {self.max_fingers}")
        n = fingers * self.cone_edges
        if n > self.max_wrenches:
            raise InvalidInputError(
                f"{fingers} fingers x {self.cone_edges} cone edges = {n} primitive wrenches, more than "
                f"max_wrenches = {self.max_wrenches} (the limit of the 6-D hull behind epsilon, which "
                "is not interruptible): use fewer cone edges or fingers, or raise max_wrenches")

    def torque_scale_for(self, length: float) -> float:
        """The torque scale in use for an object of characteristic length ``length`` (0 = ``1 / length``)."""
        return 1.0 / length if self.torque_scale == 0.0 else self.torque_scale

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


#: The declarations of the :class:`PlanOptions` fields, in order.
PLAN_OPTIONS: tuple[Option, ...] = declared_options(PlanOptions)
_BY_NAME = {n: opt for opt in PLAN_OPTIONS for n in (opt.name, *opt.aliases)}

#: Named settings: ``paper`` is the method exactly as the paper runs it (Example 1's settings).
PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(search_method="paper", torque_scale=1.0, max_restarts=0, step_size=0.5,
                  friction_coefficient=0.1, cone_edges=8, min_contact_distance=0.0),
}


def markdown_table(options) -> str:
    """The README's parameter table of ``options`` (one row per :class:`Option`)."""
    rows = ["| name | CLI | type | default | allowed | unit | meaning |",
            "| --- | --- | --- | --- | --- | --- | --- |"]
    types = {bool: "bool", int: "int", float: "double", str: "string", tuple: "int[]", Floats: "double[]",
             Strings: "string[]"}
    for opt in options:
        flags = opt.flags + (["--no-" + opt.flags[0][2:]] if opt.type is bool and opt.flags else [])
        cli = ", ".join(f"`{f}`" for f in flags) if opt.cli == "" else (opt.cli or "–")
        default = list(opt.default) if isinstance(opt.default, tuple) else opt.default
        default = str(default).lower() if opt.type is bool else default
        cells = [f"`{opt.name}`", cli, types[opt.type], f"`{default}`", opt.range_text(), opt.unit or "–",
                 opt.doc]
        escaped = [c if i < 2 else c.replace("|", "\\|") for i, c in enumerate(cells)]  # | splits a cell
        rows.append("| " + " | ".join(escaped) + " |")
    return "\n".join(rows) + "\n"
