"""Every disturbance type a scenario's ``disturbances:`` may name, as one tagged union (the ``type``
key selects the config). A module of its own, above the types it lists: ``disturbances`` (wind,
steps, gusts) and ``turbulence`` (Dryden, which builds on ``disturbances``) never import it, so the
modules form no cycle."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Union

from pydantic import Field

from quadpend.plant.disturbances import Gust, Step, Wind
from quadpend.plant.turbulence import Dryden

#: the config classes, in the order the schema lists them
DISTURBANCE_TYPES = (Wind, Step, Gust, Dryden)
if TYPE_CHECKING:  # a Union of a runtime tuple is no static type: the checker sees the common base
    from quadpend.plant.disturbances import DisturbanceConfig

    DisturbanceSpec = DisturbanceConfig
else:
    DisturbanceSpec = Annotated[Union[DISTURBANCE_TYPES], Field(discriminator="type")]  # noqa: UP007 - a Union of the registry's tuple (X | Y cannot spread one)
