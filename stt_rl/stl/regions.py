"""Named regions of the state space: axis-aligned boxes and Euclidean balls.

A box scores its signed inside-distance (the minimum over its faces), a ball ``r - ||x - c||``.
Spec files write them as TOML tables, and ``parse(..., regions=...)`` takes the same form::

    S = { x = [0, 30], y = [0, 20] }                  # box: one [lo, hi] per variable
    B = { center = { x = 5, y = 5 }, radius = 1.0 }   # ball
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Union

from .errors import SpecError
from .names import is_identifier
from .numeric import check_value, fmt_num, read_interval, read_number

__all__ = ["Box", "Ball", "Region", "box", "ball", "region_from_value", "regions_from"]


@dataclass(frozen=True)
class Box:
    """Axis-aligned box ``lo_i <= x_i <= hi_i``; robustness is the signed inside-distance.

    ``bounds``: ``((name, lo, hi), ...)``, finite float32 numbers with lo <= hi.
    """

    bounds: tuple[tuple[str, float, float], ...]

    def __post_init__(self):
        b = tuple((str(n), check_value(lo, f"box bound of {n}"),
                   check_value(hi, f"box bound of {n}")) for n, lo, hi in self.bounds)
        names = [n for n, _, _ in b]
        if not b:
            raise ValueError("a box needs at least one variable")
        if len(set(names)) != len(names):
            raise ValueError(f"box lists a variable twice: {names}")
        for n, lo, hi in b:
            if lo > hi:
                raise ValueError(f"box is empty: {n} in [{fmt_num(lo)}, {fmt_num(hi)}] has lo > hi")
        object.__setattr__(self, "bounds", b)

    @property
    def variables(self) -> frozenset[str]:
        """The names of the variables the box bounds."""
        return frozenset(n for n, _, _ in self.bounds)

    def __str__(self) -> str:
        return "box(" + ", ".join(f"{n}=[{fmt_num(lo)}, {fmt_num(hi)}]"
                                  for n, lo, hi in self.bounds) + ")"


@dataclass(frozen=True)
class Ball:
    """Euclidean ball ``||x - c|| <= r``; robustness is ``r - ||x - c||``.

    ``center``: ``((name, c), ...)``; ``radius``: >= 0. All finite float32 numbers.
    """

    center: tuple[tuple[str, float], ...]
    radius: float

    def __post_init__(self):
        c = tuple((str(n), check_value(v, f"ball center {n}")) for n, v in self.center)
        names = [n for n, _ in c]
        if not c:
            raise ValueError("a ball needs at least one variable")
        if len(set(names)) != len(names):
            raise ValueError(f"ball lists a variable twice: {names}")
        r = check_value(self.radius, "ball radius")
        if r < 0:
            raise ValueError(f"ball radius must be >= 0, got {fmt_num(r)}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "radius", r)

    @property
    def variables(self) -> frozenset[str]:
        """The names of the variables of the ball's centre."""
        return frozenset(n for n, _ in self.center)

    def __str__(self) -> str:
        cs = ", ".join(f"{n}={fmt_num(v)}" for n, v in self.center)
        return f"ball(center=({cs}), radius={fmt_num(self.radius)})"


Region = Union[Box, Ball]


def box(**bounds: tuple[float, float]) -> Box:
    """A box from keyword bounds: ``box(x=(0, 30), y=(0, 20))``."""
    return Box(tuple((n, lo, hi) for n, (lo, hi) in bounds.items()))


def ball(center: Mapping[str, float], radius: float) -> Ball:
    """A ball from its ``center`` (name -> value) and ``radius``: ``ball({"x": 5}, 1.0)``."""
    return Ball(tuple(center.items()), radius)


def _unknown(n: str, variables: tuple[str, ...], key: str, path) -> SpecError:
    return SpecError(f"unknown variable '{n}' (variables: {', '.join(variables)})", key=key,
                     path=path)


def _in_order(names, variables: tuple[str, ...] | None) -> list[str]:
    """The region's variables in the signal's order (one form per region), else as written."""
    return list(names) if variables is None else [n for n in variables if n in names]


def region_from_value(name: str, value: Any, variables: tuple[str, ...] | None, *, key: str,
                      path: str | None = None) -> Region:
    """The region ``name`` from its TOML form (or a Box/Ball, checked the same way).

    ``variables``: the signal's names, which every variable of a region in TOML form must be
    among (None: any name); a Box or Ball is taken as it is, and the parser checks its
    variables where the formula uses it. ``key`` names the value in errors
    (``spec.regions.S``), ``path`` the file. Raises SpecError.
    """
    if not is_identifier(name):
        raise SpecError(f"region name {name!r} is not an identifier", key=key, path=path)
    if isinstance(value, (Box, Ball)):
        return value
    if not isinstance(value, Mapping) or not value:
        raise SpecError("a region is a table: { x = [lo, hi], ... } for a box or "
                        "{ center = { x = .., ... }, radius = r } for a ball", key=key, path=path)
    if "center" in value or "radius" in value:
        extra = sorted(map(str, set(value) - {"center", "radius"}))
        if extra:
            raise SpecError(f"a ball has only 'center' and 'radius', found {extra}", key=key,
                            path=path)
        if "center" not in value or "radius" not in value:
            missing = "center" if "center" not in value else "radius"
            raise SpecError(f"a ball needs both 'center' and 'radius' ('{missing}' is missing)",
                            key=key, path=path)
        c = value["center"]
        if not isinstance(c, Mapping) or not c:
            raise SpecError("ball center must be a table { x = .., y = .. }", key=key + ".center",
                            path=path)
        for n in c:
            if not isinstance(n, str) or (variables is not None and n not in variables):
                raise _unknown(str(n), variables or (), f"{key}.center.{n}", path)
        r = read_number(value["radius"], key + ".radius", path)
        if r <= 0:
            raise SpecError(f"ball radius must be > 0, got {fmt_num(r)} (the ball is empty)",
                            key=key + ".radius", path=path)
        center = tuple((n, read_number(c[n], f"{key}.center.{n}", path))
                       for n in _in_order(c, variables))
        return Ball(center, r)
    for n in value:
        if not isinstance(n, str) or (variables is not None and n not in variables):
            raise _unknown(str(n), variables or (), f"{key}.{n}", path)
    bounds = tuple((n,) + read_interval(value[n], f"{key}.{n}", path, what=f"{n} in region {name}")
                   for n in _in_order(value, variables))
    return Box(bounds)


def regions_from(table: Any, variables: tuple[str, ...] | None, *, key: str,
                 path: str | None = None) -> dict[str, Region]:
    """Every region of ``table`` (name -> TOML form or Box/Ball), checked by
    ``region_from_value``; ``key`` names the table in errors. None is no regions."""
    if table is None:
        return {}
    if not isinstance(table, Mapping):
        raise SpecError(f"expected a table of regions (name -> region), got "
                        f"{type(table).__name__}", key=key, path=path)
    return {name: region_from_value(name, v, variables, key=f"{key}.{name}", path=path)
            for name, v in table.items()}
