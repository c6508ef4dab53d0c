"""Controllers behind one interface; see registry for the names."""

from pamcore.controllers.base import Command, Controller, Measurement, Reference
from pamcore.controllers.registry import CONTROLLERS, make_controller

__all__ = ["CONTROLLERS", "Command", "Controller", "Measurement", "Reference", "make_controller"]
