"""Methods as compositions: a method is a point of a small design space, a preset is a named point.

Each system that has a design space declares it once as a `MethodSpace`: its axes (each a
key of the system's scenario section with the values it may take) and its presets (the
named methods, each a value on every axis). ``[scenario].method`` selects a preset; an axis
key given explicitly in the system's section overrides that preset's value on that axis.
An axis key that is not given holds ``"preset"`` in the resolved tree, so the resolved file
still says which values were chosen by hand and ``--method`` can switch the preset of a
resolved scenario.

The composition of a run (`Composition`) is a pure function of the resolved scenario:
`MethodSpace.compose(preset, section)`. Everything downstream (controllers, actuators,
recording, figures, the theorem checks) reads the composition, never the preset's name.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from rrmpc.scenario.checks import Spec, choice
from rrmpc.wire.errors import ConfigError

__all__ = ["PRESET", "Axis", "Composition", "MethodSpace"]

#: The value of an axis key that leaves the axis to the preset of ``[scenario].method``.
PRESET = "preset"


@dataclass(frozen=True)
class Axis:
    """One axis of a design space.

    Attributes
    ----------
    name : str
        The key of the system's scenario section (e.g. ``"dual_mode"``).
    values : dict of str to str
        Every value the axis may take, each with one line saying what it means (with the
        thesis's equation numbers).
    short : dict of str to str
        The value's short name in legends and labels (default: the value itself).
    """

    name: str
    values: dict[str, str]
    short: dict[str, str] = field(default_factory=dict)

    def label(self, value: str) -> str:
        """The short name of `value` in legends."""
        return self.short.get(value, value)


@dataclass(frozen=True)
class Composition:
    """The full composition of one run: the preset it started from and every axis's value.

    Attributes
    ----------
    preset : str
        The value of ``[scenario].method``.
    values : tuple of (str, str)
        ``(axis, value)`` for every axis of the system, in the space's axis order.
    overrides : tuple of str
        The axes given explicitly in the scenario whose value differs from the preset's.
    labels : tuple of str
        The short name of every value, in axis order (for legends).
    """

    preset: str
    values: tuple[tuple[str, str], ...]
    overrides: tuple[str, ...] = ()
    labels: tuple[str, ...] = ()

    def __getitem__(self, axis: str) -> str:
        for name, value in self.values:
            if name == axis:
                return value
        raise KeyError(axis)

    def as_dict(self) -> dict[str, str]:
        """``{axis: value}`` in axis order."""
        return dict(self.values)

    @property
    def label(self) -> str:
        """The legend of a run: the preset, ``+`` if an axis was overridden, and every value.

        E.g. ``"standard: untightened, zeros, no dual mode, zero torque"``.
        """
        name = self.preset + ("+" if self.overrides else "")
        return f"{name}: {', '.join(self.labels)}" if self.labels else name

    def to_json(self) -> dict[str, Any]:
        """The ``method`` entry of ``metrics.json``: preset, composition, overrides, label."""
        return {"preset": self.preset, "composition": self.as_dict(),
                "overrides": {a: self[a] for a in self.overrides}, "label": self.label}


@dataclass(frozen=True)
class MethodSpace:
    """The design space of one system and its named presets.

    Attributes
    ----------
    system : str
        The system's name (for messages).
    section : str
        The scenario section the axis keys live in.
    axes : tuple of Axis
        The axes, in display order.
    presets : dict of str to dict of str to str
        ``{preset: {axis: value}}``; every preset gives a value on every axis.
    descriptions : dict of str to str
        One line per preset.
    """

    system: str
    section: str
    axes: tuple[Axis, ...]
    presets: dict[str, dict[str, str]]
    descriptions: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = [a.name for a in self.axes]
        for preset, values in self.presets.items():
            if sorted(values) != sorted(names):
                raise ValueError(f"preset {preset!r} of {self.system} must give every axis {names}, got {sorted(values)}")
            for axis in self.axes:
                if values[axis.name] not in axis.values:
                    raise ValueError(f"preset {preset!r}: {values[axis.name]!r} is not a value of axis {axis.name!r}")

    @property
    def names(self) -> tuple[str, ...]:
        """The preset names, in declaration order (the values of ``[scenario].method``)."""
        return tuple(self.presets)

    def axis(self, name: str) -> Axis:
        """The axis called `name`."""
        for a in self.axes:
            if a.name == name:
                return a
        raise KeyError(name)

    def spec(self) -> Spec:
        """The axis keys of the system's section: each ``"preset"`` (the default) or one of its values."""
        return {a.name: (choice(PRESET, *a.values), PRESET) for a in self.axes}

    def compose(self, preset: str, section: Mapping[str, Any]) -> Composition:
        """The composition of `preset` with the explicit axis keys of `section` over it.

        Parameters
        ----------
        preset : str
            The value of ``[scenario].method``.
        section : mapping
            The validated system section (axis keys absent or ``"preset"``: the preset's value).

        Returns
        -------
        Composition
            Every axis's value.

        Raises
        ------
        ConfigError
            If `preset` is not a preset of this system.
        """
        if preset not in self.presets:
            raise ConfigError(f"scenario.method: expected one of {', '.join(self.presets)} for system "
                              f"'{self.system}', got {preset!r}")
        base = self.presets[preset]
        values, overrides = [], []
        for a in self.axes:
            given = section.get(a.name, PRESET)
            value = base[a.name] if given == PRESET else given
            values.append((a.name, value))
            if value != base[a.name]:
                overrides.append(a.name)
        return Composition(preset, tuple(values), tuple(overrides), tuple(self.axis(n).label(v) for n, v in values))

    def preset(self, name: str) -> Composition:
        """The composition of preset `name` alone (no axis overridden)."""
        return self.compose(name, {})

    def table(self) -> list[dict[str, str]]:
        """One row per preset: ``{"method": name, axis: value, ..., "description": line}``."""
        return [{"method": name, **values, "description": self.descriptions.get(name, "")}
                for name, values in self.presets.items()]
