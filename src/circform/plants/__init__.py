"""Plants: what moves the robots (:mod:`~circform.plants.base` has the protocol).

``[plant] kind = NAME`` names a plant registered in :data:`PLANTS` (default ``"kinematic"``,
:class:`~circform.plants.kinematic.KinematicUnicycle`), or a ``"package.module:Class"`` of your
own. A plant is one module registered by name.
"""

from circform.plants.base import (
    CONTACT_DTYPE,
    STEP_CONTACT_DTYPE,
    Plant,
    PlantStep,
    no_contacts,
)
from circform.plants.kinematic import KinematicUnicycle
from circform.registry import Registry

PLANTS = Registry("plant", default="kinematic")
"""Plants by ``[plant] kind``."""
PLANTS.register("kinematic", "circform.plants.kinematic:KinematicUnicycle")
PLANTS.register("mujoco", "circform.plants.mujoco:MujocoPlant")  # needs circform[physics]

__all__ = [
    "CONTACT_DTYPE",
    "PLANTS",
    "STEP_CONTACT_DTYPE",
    "KinematicUnicycle",
    "Plant",
    "PlantStep",
    "no_contacts",
]
