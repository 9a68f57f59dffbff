"""A client of the quadhil plant: the lockstep protocol's codec (`protocol`), the links to the
plant node over zenoh and iceoryx2 (`links`), and one controller's run (`Session`).
docs/PROTOCOL.md is the specification."""

__version__ = "0.4.0"

from . import protocol
from .links import Iceoryx2Link, ZenohLink, zenoh_config
from .protocol import OUTPUTS, VERSION, ProtocolError
from .session import Plan, PlantSilent, PlantStopped, PlantTerms, Session

__all__ = ["protocol", "Session", "Plan", "PlantTerms", "PlantSilent", "PlantStopped", "ProtocolError",
           "ZenohLink", "Iceoryx2Link", "zenoh_config", "OUTPUTS", "VERSION"]
