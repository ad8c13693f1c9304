"""CasADi plant definitions (the physics) and their export to FMUs.

``PLANTS`` maps a plant name to its builder, a callable that takes optional
parameter values and returns a :class:`~plant_models.definition.PlantDefinition`.
Register further plants here; :func:`plant_models.export.build_fmu` builds any of
them by name.
"""

from __future__ import annotations

from collections.abc import Callable

from plant_models.bicycle import BicyclePlantParams, build_bicycle_plant
from plant_models.definition import PlantDefinition
from plant_models.reference import ReferencePlantParams, build_reference_plant
from plant_models.tyre import TyrePlantParams, build_tyre_plant

__all__ = [
    "PLANTS",
    "BicyclePlantParams",
    "PlantDefinition",
    "ReferencePlantParams",
    "TyrePlantParams",
    "get_plant",
]

PLANTS: dict[str, Callable[..., PlantDefinition]] = {
    "reference": build_reference_plant,
    "bicycle": build_bicycle_plant,
    "tyre": build_tyre_plant,
}
"""Plant builders by name; each is called as ``builder()`` for the defaults."""


def get_plant(name: str) -> PlantDefinition:
    """The plant registered under ``name``, with default parameters.

    Parameters
    ----------
    name : str
        A key of :data:`PLANTS`.

    Returns
    -------
    PlantDefinition
    """
    try:
        builder = PLANTS[name]
    except KeyError:
        raise ValueError(f"unknown plant {name!r}; known plants: {sorted(PLANTS)}") from None
    return builder()
